"""YAML -> validated model, with every error pointing at file:line:column.

PyYAML's composer keeps the position of every node; we construct plain
Python data from the node tree ourselves so that we can (1) remember where
each value and key sits and (2) refuse duplicate keys, which PyYAML would
silently overwrite.
"""

from __future__ import annotations

import difflib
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
        #: Paths whose value is a mapping or a list.
        self.collections: set[Loc] = set()

    def issue(self, loc: Loc, message: str, *, at_key: bool = False) -> Issue:
        """An :class:`Issue` at the nearest known position of ``loc``.

        A scalar is found at its value; a mapping or list at its key (a block
        collection's value starts on the line after the key, which is not
        where the user looks for the field), and ``at_key`` asks for the key
        of ``loc`` itself whatever its value.
        """
        pos = None
        for n in range(len(loc), -1, -1):
            sub = tuple(loc[:n])
            if sub in self.keys and ((at_key and n == len(loc)) or sub in self.collections):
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
        raise ConfigError([_syntax_issue(e, marks.file)]) from None
    except yaml.YAMLError as e:
        raise ConfigError([Issue((), f"YAML error: {e}", file=marks.file)]) from None
    if node is None:
        raise ConfigError([Issue((), "the file is empty; expected a mapping of fields", file=marks.file, line=1)])
    issues: list[Issue] = []
    data = _construct(node, (), marks, issues, yaml.SafeLoader(""))
    if issues:
        raise ConfigError(issues)
    return data


def _syntax_issue(e: yaml.MarkedYAMLError, file: Path | None) -> Issue:
    """One issue for a YAML syntax error, at the line the user has to fix."""
    problem, context = e.problem or "invalid YAML", e.context or ""
    pmark, cmark = e.problem_mark, e.context_mark
    mark = pmark or cmark
    if context.startswith("while parsing a flow") and cmark is not None:
        # An unclosed '[' or '{' is only noticed where the next token does not
        # fit, often lines later: point at the bracket, say where it broke.
        what = context[len("while parsing a ") :]
        mark = cmark
        where = f" on line {pmark.line + 1}, column {pmark.column + 1}" if pmark is not None else ""
        message = f"{what} opened here is not closed properly: {problem}{where}"
    else:
        message = f"{context}: {problem}" if context else problem
        if context and cmark is not None and pmark is not None and cmark.line != pmark.line:
            message = f"{context} (started on line {cmark.line + 1}): {problem}"
        if "'\\t'" in problem:
            message += "; YAML does not allow tabs for indentation, use spaces"
        elif "<block end>" in problem or "mapping values are not allowed" in problem:
            message += "; check the indentation of this line (and that every 'key: value' has a space after ':')"
    return Issue(
        (),
        f"YAML syntax error: {message}",
        file=file,
        line=mark.line + 1 if mark else None,
        column=mark.column + 1 if mark else None,
    )


def _construct(node: yaml.Node, loc: Loc, marks: Marks, issues: list[Issue], loader: yaml.SafeLoader) -> Any:
    marks.values[loc] = (node.start_mark.line + 1, node.start_mark.column + 1)
    if isinstance(node, (yaml.MappingNode, yaml.SequenceNode)):
        marks.collections.add(loc)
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
        raise ConfigError(_to_issues(model, e.errors(), marks)) from None


def _to_issues(root: type[BaseModel], errors: list[Any], marks: Marks) -> list[Issue]:
    """Pydantic errors -> one issue per problem, sorted by position in the file."""
    out: dict[Any, Issue] = {}
    short: dict[Loc, int] = {}  # fixed-size list that is too short -> how many items it needs
    union: dict[Loc, tuple[Any, list[str]]] = {}  # value no union member takes -> (value, complaints)
    for n, err in enumerate(errors):
        loc = _strip(err["loc"], marks)
        kind, value = err["type"], err.get("input")
        if kind in ("too_short", "too_long") and isinstance(value, (list, tuple, dict)):
            ctx = err.get("ctx") or {}
            lo, hi = ctx.get("min_length"), ctx.get("max_length")
            if (lo is None or len(value) >= lo) and (hi is None or len(value) <= hi):
                # Pydantic counts only the items that validated: the items'
                # own errors say what is wrong, this one would be noise.
                continue
        if kind == "missing" and loc and isinstance(loc[-1], int) and isinstance(value, (list, tuple)):
            # A fixed-size list that is too short: one "missing" per absent item.
            need = short[loc[:-1]] = max(short.get(loc[:-1], 0), loc[-1] + 1)
            out[("short", loc[:-1])] = marks.issue(loc[:-1], f"expected {need} items, got {len(value)}: {_show(value)}")
            continue
        if len(err["loc"]) > len(loc) and kind.endswith("_type"):
            # One complaint per member of a union (``float | str``): merge them.
            value, wants = union.setdefault(loc, (value, []))
            wants.append(_plain_message(err).split(" (")[0].removeprefix("expected "))
            out[("union", loc)] = marks.issue(loc, f"expected {' or '.join(dict.fromkeys(wants))}, got {_show(value)}")
            continue
        out[n] = _to_issue(root, err, marks)
    # In the order of the file, so that the user can fix them top to bottom.
    return sorted(out.values(), key=lambda i: (i.line or 0, i.column or 0))


def _strip(loc: Any, marks: Marks | None = None) -> Loc:
    """Drop pydantic's union member tags from an error location.

    A part that is a key of the document (a finger called ``int``) is kept.
    """
    out: Loc = ()
    for part in loc:
        if isinstance(part, str) and _is_union_tag(part) and not (marks and out + (part,) in marks.values):
            continue
        out += (part,)
    return out


def _show(value: Any, *, brief: bool = False) -> str:
    """A value as the user wrote it, for messages; ``brief`` names only its kind for collections."""
    if value is None:
        return "nothing (null)"
    if isinstance(value, dict):
        return "a mapping" if value else "an empty mapping {}"
    if isinstance(value, (list, tuple)):
        text = repr(list(value))
        return text if len(text) <= 60 and not brief else f"a list of {len(value)} item(s)"
    return repr(value)


_MAPPING_TYPES = ("model_type", "model_attributes_type", "dict_type")

_TYPE_MESSAGES = {
    "model_type": "expected a mapping of fields (key: value lines)",
    "model_attributes_type": "expected a mapping of fields (key: value lines)",
    "dict_type": "expected a mapping (key: value lines)",
    "tuple_type": "expected a list, e.g. [1, 2, 3]",
    "list_type": "expected a list, e.g. [1, 2, 3]",
    "float_type": "expected a number",
    "float_parsing": "expected a number",
    "int_type": "expected a whole number",
    "int_parsing": "expected a whole number",
    "string_type": "expected a string (put it in quotes if YAML reads it as something else)",
    "bool_type": "expected true or false",
    "finite_number": "expected a finite number (not .nan or .inf)",
}


def _plain_message(err: Any) -> str:
    """The error message in the words of the file, without pydantic jargon."""
    kind = err["type"]
    if kind in _TYPE_MESSAGES:
        return _TYPE_MESSAGES[kind]
    ctx = err.get("ctx") or {}
    value = err.get("input")
    if kind == "too_short" and isinstance(value, (list, tuple, dict)):
        return f"expected at least {ctx.get('min_length')} item(s), got {len(value)}"
    if kind == "too_long" and isinstance(value, (list, tuple, dict)):
        return f"expected at most {ctx.get('max_length')} item(s), got {len(value)}"
    msg = err["msg"]
    if msg.startswith("Value error, "):
        msg = msg[len("Value error, ") :]
    if msg.startswith("Input should be "):
        msg = "must be " + msg[len("Input should be ") :]
    return msg


def load_model(model: type[M], path: Path) -> tuple[M, Marks]:
    """Read and validate one YAML file as ``model``."""
    data, marks = read_yaml(path)
    return validate(model, data, marks), marks


def _to_issue(root: type[BaseModel], err: Any, marks: Marks) -> Issue:
    loc: Loc = _strip(err["loc"], marks)
    kind = err["type"]
    if kind == "extra_forbidden":
        owner = _model_at(root, loc[:-1])
        valid = list(owner.model_fields) if owner else []
        close = difflib.get_close_matches(str(loc[-1]), valid, n=1, cutoff=0.7)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        return marks.issue(
            loc, f"unknown key {loc[-1]!r}{hint}; valid keys here: {', '.join(valid) or '?'}", at_key=True
        )
    if kind == "missing":
        owner = _model_at(root, loc[:-1])
        doc = ""
        if owner is not None and loc and loc[-1] in owner.model_fields:
            desc = owner.model_fields[str(loc[-1])].description
            doc = f" ({desc.splitlines()[0]})" if desc else ""
        return marks.issue(loc, f"required field {loc[-1]!r} is missing{doc}")
    msg = _plain_message(err)
    if kind == "string_pattern_mismatch":
        msg = "a name must match [a-z][a-z0-9_]* (lower case letter, then lower case letters, digits, _)"
    value = err.get("input")
    if kind in ("too_short", "too_long") or (isinstance(value, str) and repr(value) in msg):
        shown = ""
    elif isinstance(value, (dict, list, tuple)) or value is None:
        shown = f", got {_show(value, brief=kind in _MAPPING_TYPES)}" if kind in _TYPE_MESSAGES else ""
    else:
        shown = f", got {value!r}"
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
