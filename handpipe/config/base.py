"""Pieces every config model shares: the strict base model, names, ranges."""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import AfterValidator, BaseModel, ConfigDict, GetCoreSchemaHandler, StringConstraints
from pydantic_core import CoreSchema, PydanticCustomError, core_schema

NAME_PATTERN = r"^[a-z][a-z0-9_]*$"


#: A name that becomes an XML attribute, a file name and a column name.
Name = Annotated[str, StringConstraints(pattern=NAME_PATTERN, max_length=64)]


def _ordered_pair(v: tuple[float, float]) -> tuple[float, float]:
    if v[0] > v[1]:
        raise ValueError(f"lower limit {v[0]} is above upper limit {v[1]}")
    return v


#: A [lower, upper] pair.
Range = Annotated[tuple[float, float], AfterValidator(_ordered_pair)]

#: Scalar schemas made strict: no ``true`` or ``'6.5'`` for a number, no ``1`` or ``'yes'`` for a bool,
#: no ``3.0`` for a whole number. An int is still a float, and lists still become tuples.
_STRICT_SCALARS = ("float", "int", "bool")


def _make_strict(schema: Any) -> None:
    """Walk a core schema (in place) and make every number and bool in it strict."""
    if isinstance(schema, list):
        for item in schema:
            _make_strict(item)
        return
    if not isinstance(schema, dict):
        return
    kind = schema.get("type")
    if kind in _STRICT_SCALARS:
        schema["strict"] = True
    elif kind == "literal" and any(type(v) is int for v in schema.get("expected", ())):
        expected = " or ".join(repr(v) for v in schema["expected"])
        inner = dict(schema)
        schema.clear()
        schema.update(core_schema.no_info_before_validator_function(_literal_guard(expected), inner))
        return
    for key, value in schema.items():
        if key not in ("default", "metadata"):  # data, not schemas: a default dict must stay as it is
            _make_strict(value)


def _literal_guard(expected: str) -> Any:
    """A before-validator that refuses a bool for a literal of numbers."""

    def guard(value: Any) -> Any:
        if isinstance(value, bool):  # True == 1: Literal[1, -1] would take it
            raise PydanticCustomError("literal_error", "Input should be {expected}", {"expected": expected})
        return value

    return guard


class Model(BaseModel):
    """Base of every config model: frozen, no unknown keys, finite numbers, strict scalar types.

    Strict scalars: pydantic's lax mode reads ``max_force: true`` as 1 N and
    ``radius: '6.5'`` as 6.5; every config model inherits this class, so the
    rule is made here once, on the schema each model class builds.
    """

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False, use_attribute_docstrings=True)

    @classmethod
    def __get_pydantic_core_schema__(cls, source: type[BaseModel], handler: GetCoreSchemaHandler, /) -> CoreSchema:
        schema = handler(source)
        _make_strict(schema)
        return schema
