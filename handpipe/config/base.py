"""Pieces every config model shares: the strict base model, names, ranges."""

from __future__ import annotations

from typing import Annotated

from pydantic import AfterValidator, BaseModel, ConfigDict, StringConstraints

NAME_PATTERN = r"^[a-z][a-z0-9_]*$"


#: A name that becomes an XML attribute, a file name and a column name.
Name = Annotated[str, StringConstraints(pattern=NAME_PATTERN, max_length=64)]


def _ordered_pair(v: tuple[float, float]) -> tuple[float, float]:
    if v[0] > v[1]:
        raise ValueError(f"lower limit {v[0]} is above upper limit {v[1]}")
    return v


#: A [lower, upper] pair.
Range = Annotated[tuple[float, float], AfterValidator(_ordered_pair)]


class Model(BaseModel):
    """Base of every config model: frozen, no unknown keys, finite numbers."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False, use_attribute_docstrings=True)
