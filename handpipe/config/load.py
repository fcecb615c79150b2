"""YAML -> validated model, with every error pointing at file:line:column.

PyYAML's composer keeps the position of every node; we construct plain
Python data from the node tree ourselves so that we can (1) remember where
each value and key sits and (2) refuse duplicate keys, which PyYAML would
silently overwrite.
"""

from __future__ import annotations

import types
import typing
from pathlib import Path
from typing import Any, TypeVar

import yaml
from pydantic import BaseModel, ValidationError

from handpipe.errors import ConfigError, Issue

M = TypeVar("M", bound=BaseModel)
Loc = tuple[str | int, ...]


class Marks:
    """Source positions of a YAML document, by field path."""

    def __init__(self, file: Path | None):
        self.file = file
        self.values: dict[Loc, tuple[int, int]] = {}
        self.keys: dict[Loc, tuple[int, int]] = {}

    def issue(self, loc: Loc, message: str, *, at_key: bool = False) -> Issue:
        """An :class:`Issue` at the nearest known position of ``loc``."""
        pos = None
        for n in range(len(loc), -1, -1):
            sub = tuple(loc[:n])
            if at_key and n == len(loc) and sub in self.keys:
                pos = self.keys[sub]
                break
            if sub in self.values:
                pos = self.values[sub]
                break
        line, col = pos if pos else (None, None)
        return Issue(path=tuple(loc), message=message, file=self.file, line=line, column=col)


def read_yaml(path: Path) -> tuple[Any, Marks]:
    """Parse one YAML file into plain data and the positions of its nodes.

    Raises:
        ConfigError: the file is missing, not UTF-8, not YAML, or has duplicate keys.
    """
    path = Path(path)
    marks = Marks(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError([Issue((), "file not found", file=path)]) from None
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError([Issue((), f"cannot read file: {e}", file=path)]) from None
    return parse_yaml(text, marks), marks


def parse_yaml(text: str, marks: Marks) -> Any:
    """Parse YAML text; see :func:`read_yaml`."""
    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.MarkedYAMLError as e:
        mark = e.problem_mark or e.context_mark
        problem = " ".join(p for p in (e.context, e.problem) if p)
        raise ConfigError(
            [
                Issue(
                    (),
                    f"YAML syntax error: {problem}",
                    file=marks.file,
                    line=mark.line + 1 if mark else None,
                    column=mark.column + 1 if mark else None,
                )
            ]
        ) from None
    except yaml.YAMLError as e:
        raise ConfigError([Issue((), f"YAML error: {e}", file=marks.file)]) from None
    if node is None:
        raise ConfigError([Issue((), "the file is empty; expected a mapping of fields", file=marks.file, line=1)])
    issues: list[Issue] = []
    data = _construct(node, (), marks, issues, yaml.SafeLoader(""))
    if issues:
        raise ConfigError(issues)
    return data


def _construct(node: yaml.Node, loc: Loc, marks: Marks, issues: list[Issue], loader: yaml.SafeLoader) -> Any:
    marks.values[loc] = (node.start_mark.line + 1, node.start_mark.column + 1)
    if isinstance(node, yaml.MappingNode):
        out: dict[Any, Any] = {}
        for key_node, value_node in node.value:
            key = loader.construct_object(key_node, deep=True) if isinstance(key_node, yaml.ScalarNode) else None
            kpos = (key_node.start_mark.line + 1, key_node.start_mark.column + 1)
            if not isinstance(key, (str, int)) or isinstance(key, bool):
                issues.append(Issue(loc, f"keys must be plain names, got {key_node.value!r}", marks.file, *kpos))
                continue
            key = str(key) if not isinstance(key, int) else key
            if key in out:
                first = marks.keys[loc + (key,)]
                issues.append(
                    Issue(loc + (key,), f"duplicate key {key!r} (first defined on line {first[0]})", marks.file, *kpos)
                )
                continue
            marks.keys[loc + (key,)] = kpos
            out[key] = _construct(value_node, loc + (key,), marks, issues, loader)
        return out
    if isinstance(node, yaml.SequenceNode):
        return [_construct(v, loc + (i,), marks, issues, loader) for i, v in enumerate(node.value)]
    return loader.construct_object(node, deep=True)


def validate(model: type[M], data: Any, marks: Marks) -> M:
    """Validate plain data against ``model``; every pydantic error becomes an Issue."""
    try:
        return model.model_validate(data)
    except ValidationError as e:
        raise ConfigError([_to_issue(model, err, marks) for err in e.errors()]) from None


def load_model(model: type[M], path: Path) -> tuple[M, Marks]:
    """Read and validate one YAML file as ``model``."""
    data, marks = read_yaml(path)
    return validate(model, data, marks), marks


def _to_issue(root: type[BaseModel], err: Any, marks: Marks) -> Issue:
    loc: Loc = tuple(p for p in err["loc"] if not (isinstance(p, str) and _is_union_tag(p)))
    kind = err["type"]
    if kind == "extra_forbidden":
        owner = _model_at(root, loc[:-1])
        valid = ", ".join(owner.model_fields) if owner else "?"
        return marks.issue(loc, f"unknown key {loc[-1]!r}; valid keys here: {valid}", at_key=True)
    if kind == "missing":
        owner = _model_at(root, loc[:-1])
        doc = ""
        if owner is not None and loc and loc[-1] in owner.model_fields:
            desc = owner.model_fields[str(loc[-1])].description
            doc = f" ({desc.splitlines()[0]})" if desc else ""
        return marks.issue(loc, f"required field {loc[-1]!r} is missing{doc}")
    msg = err["msg"]
    if msg.startswith("Value error, "):
        msg = msg[len("Value error, ") :]
    if kind == "string_pattern_mismatch":
        msg = "a name must match [a-z][a-z0-9_]* (lower case letter, then lower case letters, digits, _)"
    value = err.get("input")
    shown = "" if isinstance(value, (dict, list)) or kind in ("missing",) else f", got {value!r}"
    return marks.issue(loc, f"{msg}{shown}")


def _is_union_tag(part: str) -> bool:
    # pydantic inserts the member type of a union into the loc ("float", "str", "function-after[...]").
    return part in ("float", "str", "int", "tuple", "list") or "[" in part


def _model_at(root: type[BaseModel], loc: Loc) -> type[BaseModel] | None:
    """The model class found by walking ``loc`` through field annotations."""
    current: Any = root
    for part in loc:
        current = _unwrap(current)
        if isinstance(current, type) and issubclass(current, BaseModel):
            if not isinstance(part, str) or part not in current.model_fields:
                return None
            current = current.model_fields[part].annotation
            continue
        current = _element(current)
        if current is None:
            return None
    current = _unwrap(current)
    return current if isinstance(current, type) and issubclass(current, BaseModel) else None


def _unwrap(tp: Any) -> Any:
    """Strip Optional/Annotated down to a model class when there is one."""
    while True:
        origin = typing.get_origin(tp)
        if origin is typing.Annotated:
            tp = typing.get_args(tp)[0]
        elif origin in (typing.Union, types.UnionType):
            models = [a for a in typing.get_args(tp) if isinstance(a, type) and issubclass(a, BaseModel)]
            if not models:
                return tp
            tp = models[0]
        else:
            return tp


def _element(tp: Any) -> Any:
    """The element type of a tuple/list/dict annotation."""
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (tuple, list) and args:
        return args[0]
    if origin is dict and len(args) == 2:
        return args[1]
    return None
