"""YAML -> validated model, with every error pointing at file:line:column.

We build the node tree from libyaml's event stream ourselves (PyYAML's own
composer is recursive, follows aliases without counting and keeps every
tag) and construct plain Python data from it, so that we can

1. remember where each value and key sits,
2. refuse duplicate keys, which PyYAML would silently overwrite,
3. bound the work a hostile file can cause: its size, nesting depth, number
   of values (aliases expanded) and number of aliases, each refused at the
   line that crosses the limit before the work is done, and
4. refuse every tag but the five standard scalar ones (``!!str``, ``!!int``,
   ``!!float``, ``!!bool``, ``!!null``) and merge keys (``<<``).

Nothing quotes a file that is not a config: a document that is not a mapping
is described by its kind and size, binary data as binary data, and any value
shown in a message is cut to :data:`MAX_QUOTE` characters.
"""

from __future__ import annotations

import contextlib
import difflib
import gc
import os
import re
import stat
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator, TypeVar

import yaml
from pydantic import BaseModel, ValidationError

from handpipe.errors import ConfigError, Issue

M = TypeVar("M", bound=BaseModel)
Loc = tuple[str | int, ...]

#: Largest config file read [bytes]. The largest shipped config or baseline is 13 KB.
MAX_BYTES = 4 * 1024 * 1024
#: Deepest nesting of lists and mappings (aliases expanded). Shipped configs nest 6 deep.
MAX_DEPTH = 64
#: Most values (scalars, lists and mappings, aliases expanded) in one file. Shipped: at most 1,016.
MAX_NODES = 50_000
#: Most problems kept from one validation; the rest are counted (:attr:`ConfigError.more`).
MAX_ISSUES = 1_000
#: Most aliases (``*name``) in one file. Shipped configs use none.
MAX_ALIASES = 1_000
#: Longest value quoted in a message [characters]; longer ones are cut.
MAX_QUOTE = 60
#: Files up to this size [characters] get PyYAML's wordier syntax messages (a second, slow parse).
FRIENDLY_SYNTAX_CHARS = 256 * 1024

_TAG = "tag:yaml.org,2002:"
_STR, _INT, _FLOAT, _BOOL, _NULL = (_TAG + k for k in ("str", "int", "float", "bool", "null"))
_MERGE = _TAG + "merge"
#: What a plain scalar may resolve to besides the scalar tags; read as text.
_AS_TEXT = (_TAG + "timestamp", _TAG + "value")
#: libyaml's parser when PyYAML was built with it (20x faster), else PyYAML's own.
_FAST_LOADER: Any = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
_RESOLVER = yaml.resolver.Resolver()
_CONSTRUCTOR = yaml.constructor.SafeConstructor()
_SCALAR_TAGS = {
    _STR: _CONSTRUCTOR.construct_yaml_str,
    _INT: _CONSTRUCTOR.construct_yaml_int,
    _FLOAT: _CONSTRUCTOR.construct_yaml_float,
    _BOOL: _CONSTRUCTOR.construct_yaml_bool,
    _NULL: _CONSTRUCTOR.construct_yaml_null,
}
_WHAT_TAG = {_STR: "text", _INT: "a whole number", _FLOAT: "a number", _BOOL: "true or false", _NULL: "null"}
_NON_PRINTABLE = yaml.reader.Reader.NON_PRINTABLE
#: A float of YAML 1.2's core schema (exponent without a dot or sign), which YAML 1.1 reads as text.
_FLOAT_1_2 = re.compile(r"[-+]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][-+]?[0-9]+)?\Z")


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
        ConfigError: the file is missing, not a regular file, too large, not
            UTF-8, not YAML, over a limit, or has duplicate keys or tags.
    """
    path = Path(path)
    marks = Marks(path)
    return parse_yaml(_read_text(path), marks), marks


def _read_text(path: Path) -> str:
    """The text of a config file, read only if it is a regular file and at most :data:`MAX_BYTES` long."""

    def refuse(message: str, line: int | None = None) -> ConfigError:
        return ConfigError([Issue((), message, file=path, line=line)])

    if Path(os.path.realpath(path)).parts[1:2] in (("proc",), ("sys",)):
        # The kernel's files pass for regular ones (size 0 or 4096, any content): never configs.
        raise refuse("is a file of the kernel (/proc, /sys), not a config file")
    try:
        # O_NONBLOCK: opening a FIFO must not wait for a writer; it is refused below.
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise refuse("file not found") from None
    except OSError as e:
        raise refuse(f"cannot read file: {e.strerror or e}") from None
    st = os.fstat(fd)
    if not stat.S_ISREG(st.st_mode):
        os.close(fd)
        if stat.S_ISDIR(st.st_mode):
            raise refuse("is a folder, not a config file")
        raise refuse(f"is not a regular file ({_file_kind(st.st_mode)}); a config is a regular file")
    with os.fdopen(fd, "rb") as f:
        try:
            data = f.read(MAX_BYTES + 1)  # never more: a file can grow while it is read
        except OSError as e:
            raise refuse(f"cannot read file: {e.strerror or e}") from None
    if len(data) > MAX_BYTES:
        size = f"{st.st_size} bytes" if st.st_size > MAX_BYTES else f"more than {MAX_BYTES} bytes"
        raise refuse(f"the file is {size}; a config may be at most {MAX_BYTES} bytes ({MAX_BYTES >> 20} MiB)")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        line = data[: e.start].count(b"\n") + 1
        raise refuse(f"not YAML text: byte 0x{data[e.start]:02X} on line {line} is not UTF-8 (binary data?)", line) from None


def _file_kind(mode: int) -> str:
    for test, kind in ((stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISFIFO, "a named pipe"), (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return kind
    return "not a file"


def parse_yaml(text: str, marks: Marks) -> Any:
    """Parse YAML text; see :func:`read_yaml`."""
    file = marks.file
    if len(text) > MAX_BYTES:
        raise ConfigError([Issue((), f"the text is {len(text)} characters; a config may be at most {MAX_BYTES}", file=file)])
    bad = _NON_PRINTABLE.search(text)
    if bad:
        line = text.count("\n", 0, bad.start()) + 1
        raise ConfigError([Issue((), f"not YAML text: control character #x{ord(bad.group()):02X} on line {line} "
                                     "(binary data?)", file=file, line=line)])
    with _collector_paused():
        node = _compose(text, file)
        if node is None:
            raise ConfigError([Issue((), "the file is empty; expected a mapping of fields", file=file, line=1)])
        issues: list[Issue] = []
        data = _construct(node, (), marks, issues)
    if issues:
        raise ConfigError(issues)
    return data


@contextlib.contextmanager
def _collector_paused() -> Iterator[None]:
    """Pause Python's cycle collector: it would rescan the growing (acyclic) node tree
    every few hundred nodes, which doubles the time a large file takes."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


@dataclass
class _Open:
    """A list or mapping whose end event has not come yet."""

    node: yaml.CollectionNode
    anchor: str | None
    size: int = 1
    height: int = 1
    key: yaml.Node | None = None
    items: list[Any] = field(default_factory=list)


def _compose(text: str, file: Path | None) -> yaml.Node | None:
    """The node tree of a one-document YAML text, built from the parser's events without recursion.

    Raises:
        ConfigError: a syntax error, more than one document, or a limit crossed
            (at the line that crosses it, before any expansion is done).
    """

    def refuse(mark: Any, message: str) -> ConfigError:
        return ConfigError([Issue((), message, file=file, line=mark.line + 1, column=mark.column + 1)])

    anchors: dict[str, tuple[yaml.Node, int, int, Any]] = {}  # name -> node, size, height, mark
    stack: list[_Open] = []
    total = aliases = documents = 0
    root: yaml.Node | None = None
    starts: dict[type[yaml.CollectionStartEvent], type[yaml.CollectionNode]] = {
        yaml.SequenceStartEvent: yaml.SequenceNode, yaml.MappingStartEvent: yaml.MappingNode}
    done: tuple[yaml.Node, int, int]  # the node just completed, its size and height
    try:
        for ev in yaml.parse(text, Loader=_FAST_LOADER):
            # PyYAML's stubs give a node a str tag and yaml.error.Mark marks: here a plain value has no tag yet
            # (None: _scalar resolves it) and the C parser's marks are yaml._yaml.Mark (the same line and column).
            if isinstance(ev, yaml.ScalarEvent):
                total += 1
                if total > MAX_NODES:
                    raise refuse(ev.start_mark, f"more than {MAX_NODES} values in one file, the limit for a config")
                scalar = yaml.ScalarNode(_scalar_tag(ev), ev.value, ev.start_mark, ev.end_mark, style=ev.style)  # type: ignore[arg-type]
                done = (scalar, 1, 0)
                anchor = ev.anchor
            elif isinstance(ev, yaml.CollectionStartEvent):  # a list or a mapping
                total += 1
                if total > MAX_NODES:
                    raise refuse(ev.start_mark, f"more than {MAX_NODES} values in one file, the limit for a config")
                if len(stack) >= MAX_DEPTH:
                    raise refuse(ev.start_mark, f"lists and mappings nested more than {MAX_DEPTH} deep, "
                                                "the limit for a config")
                # An explicit tag is kept, to be refused; the plain kinds carry none.
                tag = ev.tag if ev.tag not in (None, "!") else None
                opened = starts[type(ev)](tag, [], ev.start_mark, ev.end_mark, flow_style=ev.flow_style)  # type: ignore[arg-type]
                stack.append(_Open(opened, ev.anchor))
                continue
            elif isinstance(ev, yaml.CollectionEndEvent):
                top = stack.pop()
                top.node.value, top.node.end_mark = top.items, ev.end_mark
                done, anchor = (top.node, top.size, top.height), top.anchor
            elif isinstance(ev, yaml.AliasEvent):
                aliases += 1
                if aliases > MAX_ALIASES:
                    raise refuse(ev.start_mark, f"more than {MAX_ALIASES} aliases (*name) in one file")
                name = ev.anchor or ""  # the parser gives every alias a name
                if name not in anchors:
                    raise refuse(ev.start_mark, f"alias *{_cut(name)} has no complete anchor "
                                                f"&{_cut(name)} above it")
                node, size, height, _ = anchors[name]
                total += size  # what constructing it will walk: an alias of a list of aliases multiplies
                if total > MAX_NODES:
                    raise refuse(ev.start_mark, f"alias *{_cut(name)} ({size} values) takes the file over "
                                                f"{MAX_NODES} values, the limit for a config")
                if len(stack) + height > MAX_DEPTH:
                    raise refuse(ev.start_mark, f"alias *{_cut(name)} nests lists and mappings more than "
                                                f"{MAX_DEPTH} deep, the limit for a config")
                done, anchor = (node, size, height), None
            elif isinstance(ev, yaml.DocumentStartEvent):
                documents += 1
                if documents > 1:
                    raise refuse(ev.start_mark, "the file holds more than one YAML document (---); a config is one")
                continue
            else:  # stream start and end, document end
                continue
            if anchor is not None:
                if anchor in anchors:
                    first = anchors[anchor][3]
                    raise refuse(done[0].start_mark, f"anchor &{_cut(anchor)} is defined twice "
                                                     f"(first on line {first.line + 1})")
                anchors[anchor] = (*done, done[0].start_mark)
            if not stack:
                root = done[0]
                continue
            parent = stack[-1]
            parent.size += done[1]
            if done[2] >= parent.height:
                parent.height = done[2] + 1
            if parent.node.__class__ is yaml.SequenceNode:
                parent.items.append(done[0])
            elif parent.key is None:
                parent.key = done[0]
            else:
                parent.items.append((parent.key, done[0]))
                parent.key = None
    except yaml.MarkedYAMLError as e:
        raise ConfigError([_syntax_issue(e, file, text)]) from None
    except yaml.YAMLError as e:
        raise ConfigError([Issue((), f"YAML error: {_cut(str(e).splitlines()[0], 200)}", file=file)]) from None
    return root


def _scalar_tag(ev: yaml.ScalarEvent) -> str | None:
    """The tag of a scalar: its explicit tag, text when quoted, None for a plain scalar (resolved by :func:`_scalar`)."""
    if ev.tag not in (None, "!"):
        return ev.tag
    # Resolving is a handful of regexes per value: it waits until the limits have passed.
    return None if ev.implicit[0] else _STR


def _resolve(node: yaml.ScalarNode) -> str:
    """What YAML 1.1 reads a plain scalar as; dates and ``=`` are text here, and ``1e-3`` is a number.

    YAML 1.1 wants a dot and a signed exponent (``1.0e-3``), so ``1e-3`` and
    ``2.5e3`` are text to PyYAML; the lax models used to read such text as a
    number, the strict ones would refuse it. YAML 1.2 reads it as a number: so do we.
    """
    tag = _RESOLVER.resolve(yaml.ScalarNode, node.value, (True, False))
    if tag == _STR and _FLOAT_1_2.match(node.value):
        return _FLOAT
    return _STR if tag in _AS_TEXT else tag


def _syntax_issue(e: yaml.MarkedYAMLError, file: Path | None, text: str = "") -> Issue:
    """One issue for a YAML syntax error, at the line the user has to fix."""
    if 0 < len(text) <= FRIENDLY_SYNTAX_CHARS and _bracket_depth(text) <= MAX_DEPTH:
        # libyaml's messages are terse ("did not find expected ',' or ']'"); PyYAML's own
        # parser says what it found instead. It is 20x slower, and quadratic in the depth
        # of nested brackets, so only for files of human size and depth.
        try:
            for _ in yaml.parse(text, Loader=yaml.SafeLoader):
                pass
        except yaml.MarkedYAMLError as friendly:
            if _line(friendly.problem_mark) == _line(e.problem_mark):  # the same problem, in other words
                e = friendly
    problem, context = _cut_quotes(e.problem or "invalid YAML"), _cut_quotes(e.context or "")
    pmark, cmark = e.problem_mark, e.context_mark
    mark = pmark or cmark
    if "nesting depth" in problem:  # libyaml's own limit (1000) on a line it scans whole before our limit
        return Issue((), f"lists and mappings nested more than {MAX_DEPTH} deep, the limit for a config", file=file,
                     line=mark.line + 1 if mark else None, column=mark.column + 1 if mark else None)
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


def _line(mark: Any) -> int | None:
    return mark.line if mark is not None else None


def _bracket_depth(text: str) -> int:
    """The deepest nesting of ``[`` and ``{`` in a text (quotes and comments not told apart: an estimate)."""
    depth = deepest = 0
    for c in re.findall(r"[][{}]", text):
        depth = depth + 1 if c in "[{" else max(0, depth - 1)
        deepest = max(deepest, depth)
    return deepest


def _cut(text: str, n: int = MAX_QUOTE) -> str:
    """``text`` cut to ``n`` characters, the cut marked."""
    return text if len(text) <= n else text[: n - 3] + "..."


def _cut_quotes(message: str) -> str:
    """A PyYAML message with every quoted snippet (an alias, a tag, a character) cut to :data:`MAX_QUOTE`."""
    return re.sub(r"'([^']{%d,})'" % (MAX_QUOTE + 1), lambda m: repr(_cut(m.group(1))), message)


def _tag_name(tag: str) -> str:
    """A tag as written in YAML: ``!!binary`` for the standard ones, cut to :data:`MAX_QUOTE`."""
    return _cut("!!" + tag[len(_TAG) :] if tag.startswith(_TAG) else tag)


def _refused_tag(node: yaml.Node) -> str:
    return (
        f"tag {_tag_name(node.tag)} is not allowed: a config holds plain text, numbers, true/false, null, "
        "lists and mappings (the only tags allowed are !!str, !!int, !!float, !!bool and !!null, on single values)"
    )


_REFUSED = object()  # a value whose issue is already recorded


def _construct(node: yaml.Node, loc: Loc, marks: Marks, issues: list[Issue]) -> Any:
    """Plain data of a node (recursion bounded by :data:`MAX_DEPTH`); positions go into ``marks``."""
    pos = (node.start_mark.line + 1, node.start_mark.column + 1)
    marks.values[loc] = pos
    if isinstance(node, yaml.CollectionNode):
        marks.collections.add(loc)
        if node.tag is not None:
            issues.append(Issue(loc, _refused_tag(node), marks.file, *pos))
            return _REFUSED
    if isinstance(node, yaml.MappingNode):
        out: dict[Any, Any] = {}
        for key_node, value_node in node.value:
            kpos = (key_node.start_mark.line + 1, key_node.start_mark.column + 1)
            if isinstance(key_node, yaml.ScalarNode) and (key_node.tag or _resolve(key_node)) == _MERGE:
                issues.append(Issue(loc, "merge keys (<<) are not supported; write the keys out", marks.file, *kpos))
                continue
            key = _scalar(key_node, loc, marks, issues) if isinstance(key_node, yaml.ScalarNode) else _REFUSED
            if key is _REFUSED and isinstance(key_node, yaml.ScalarNode):
                continue
            if not isinstance(key, (str, int)) or isinstance(key, bool):
                got = "a list" if isinstance(key_node, yaml.SequenceNode) else "a mapping" if key is _REFUSED else _show(key)
                issues.append(Issue(loc, f"keys must be plain names, got {got}", marks.file, *kpos))
                continue
            if key in out:
                first = marks.keys[loc + (key,)]
                issues.append(
                    Issue(loc + (key,), f"duplicate key {_show(key)} (first defined on line {first[0]})", marks.file, *kpos)
                )
                continue
            marks.keys[loc + (key,)] = kpos
            out[key] = _construct(value_node, loc + (key,), marks, issues)
        return out
    if isinstance(node, yaml.SequenceNode):
        return [_construct(v, loc + (i,), marks, issues) for i, v in enumerate(node.value)]
    if not isinstance(node, yaml.ScalarNode):  # _compose makes only these three kinds
        raise TypeError(f"not a YAML node: {node!r}")
    return _scalar(node, loc, marks, issues)


def _scalar(node: yaml.ScalarNode, loc: Loc, marks: Marks, issues: list[Issue]) -> Any:
    """The value of a scalar by its tag; a tag that is not a standard scalar one is an issue."""
    pos = (node.start_mark.line + 1, node.start_mark.column + 1)
    tag = node.tag or _resolve(node)
    if tag == _MERGE:  # '<<' as a value, not a key: nothing to merge, just text
        return node.value
    construct = _SCALAR_TAGS.get(tag)
    if construct is None:
        issues.append(Issue(loc, _refused_tag(node), marks.file, *pos))
        return _REFUSED
    try:
        return construct(node)
    except (ValueError, KeyError, OverflowError):
        # '!!int abc', '!!bool maybe', or a whole number of more than 4,300 digits (Python's limit).
        what = f"{len(node.value)} characters" if len(node.value) > MAX_QUOTE else repr(node.value)
        issues.append(Issue(loc, f"cannot read {what} as {_WHAT_TAG[tag]}", marks.file, *pos))
        return _REFUSED


def validate(model: type[M], data: Any, marks: Marks) -> M:
    """Validate plain data against ``model``; every pydantic error becomes an Issue.

    A document that is not a mapping (a text file, ``/etc/passwd``) is
    described by its kind and size, never quoted.
    """
    if not isinstance(data, dict):
        line, col = marks.values.get((), (None, None))
        found = _kind(data)
        raise ConfigError([Issue((), f"expected a mapping of fields (key: value lines), found {found}; "
                                     "is this a config file?", marks.file, line, col)])
    try:
        return model.model_validate(data)
    except ValidationError as e:
        errors = e.errors()
        # Converting an error costs more than finding it: the first MAX_ISSUES are kept, the rest counted.
        raise ConfigError(_to_issues(model, errors[:MAX_ISSUES], marks), more=max(0, len(errors) - MAX_ISSUES)) from None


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
    """A value as the user wrote it, for messages, at most about :data:`MAX_QUOTE` characters.

    ``brief`` names only the kind of a collection.
    """
    if value is None:
        return "nothing (null)"
    if isinstance(value, bool):
        return "true" if value else "false"  # YAML's words, not Python's
    if isinstance(value, dict):
        return "a mapping" if value else "an empty mapping {}"
    if isinstance(value, (list, tuple)):
        text = repr(list(value))
        return text if len(text) <= MAX_QUOTE and not brief else f"a list of {len(value)} item(s)"
    if isinstance(value, int) and abs(value) >= 10**MAX_QUOTE:
        return f"a whole number of {len(str(abs(value)))} digits"
    if isinstance(value, str) and len(value) > MAX_QUOTE:
        return f"{_cut(value)!r} (a string of {len(value)} characters)"
    return repr(value)


def _kind(value: Any) -> str:
    """What a value is, without any of its content (for documents that may not be configs)."""
    if value is None:
        return "nothing (null)"
    if isinstance(value, bool):
        return "true or false"
    if isinstance(value, (int, float)):
        return "a single number"
    if isinstance(value, str):
        return f"a string of {len(value)} characters"
    if isinstance(value, list):
        return f"a list of {len(value)} item(s)"
    return "a mapping"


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
    "int_from_float": "expected a whole number",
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
    if kind == "string_too_long":
        return f"expected at most {ctx.get('max_length')} characters"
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
        close = difflib.get_close_matches(_cut(str(loc[-1])), valid, n=1, cutoff=0.7)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        return marks.issue(
            loc, f"unknown key {_show(loc[-1])}{hint}; valid keys here: {', '.join(valid) or '?'}", at_key=True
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
        shown = f", got {_show(value)}"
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
