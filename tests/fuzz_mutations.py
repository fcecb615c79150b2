"""Seeded mutations of a YAML config, for tests/test_fuzz_configs.py.

Each mutator takes a seeded :class:`random.Random` and the config's text and
returns the mutant's bytes and a short description of what it did. Some work
on the parsed data (delete a key, change a type, put in an extreme number)
and dump it again; others work on the text (truncate, flip bytes, add tags,
nest deeply, add aliases, duplicate a key line), so that the YAML layer sees
hostile text and the models see hostile values.
"""

from __future__ import annotations

import copy
import functools
import random
from typing import Any, Callable

import yaml

Mutant = tuple[bytes, str]
Path_ = tuple[Any, ...]

#: Values that stress the number fields: zero, negatives, the ends of float64, not-a-numbers, huge ints.
EXTREME_NUMBERS: tuple[Any, ...] = (0, -1, -0.0, 1e308, -1e308, 1e-308, 5e-324, 2**63, -(2**63) - 1, 10**30, 10**400,
                                    float("nan"), float("inf"), "nan", "inf", "1e308", 1e6, 1e-9)
#: Values of other types, put where anything is expected.
OTHER_TYPES: tuple[Any, ...] = (True, False, None, "6.5", "", "x" * 300, [], [1, 2], {}, {"a": 1}, [[1, [2, [3]]]])
#: Text that names things: unicode letters, control-like characters, path tricks.
UNICODE: tuple[str, ...] = ("ñandú", "名前", "\u202egnp.exe", "😀", "a\u2028b", "\ufeffname", "Ä" * 70, "../../etc/passwd",
                            "/etc/passwd", "con", "a b", "é\u0301")
#: Tags of every form: constructors, local tags, standard non-scalar tags, scalar tags.
TAGS: tuple[str, ...] = ("!!python/object/apply:os.system", "!!python/name:os.system", "!evil", "!!binary", "!!set",
                         "!!omap", "!!timestamp", "!!str", "!!int", "!!float", "!!bool", "!!null", "!!map", "!!seq",
                         "!<tag:yaml.org,2002:str>", "!")


def _paths(data: Any, prefix: Path_ = ()) -> list[Path_]:
    """Every path into ``data`` (mapping keys and list indices), the root excluded."""
    out: list[Path_] = []
    items = data.items() if isinstance(data, dict) else enumerate(data) if isinstance(data, list) else ()
    for k, v in items:
        out.append(prefix + (k,))
        out.extend(_paths(v, prefix + (k,)))
    return out


def _parent(data: Any, path: Path_) -> Any:
    for k in path[:-1]:
        data = data[k]
    return data


# libyaml when PyYAML has it: the pure-Python dumper takes seconds for the mutants of one hand.
_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
_DUMPER = getattr(yaml, "CSafeDumper", yaml.SafeDumper)


@functools.lru_cache(maxsize=32)
def _parsed(text: str) -> Any:
    return yaml.load(text, Loader=_LOADER)


def _dump(data: Any) -> bytes:
    return yaml.dump(data, Dumper=_DUMPER, sort_keys=False, allow_unicode=True, width=1000).encode("utf-8")


def _with_data(fn: Callable[[random.Random, Any], str]) -> Callable[[random.Random, str], Mutant]:
    """A mutator of the parsed data, dumped again as YAML."""

    def mutate(rng: random.Random, text: str) -> Mutant:
        data = copy.deepcopy(_parsed(text))
        what = fn(rng, data)
        return _dump(data), what

    mutate.__name__ = fn.__name__
    return mutate


def _set_one(rng: random.Random, data: Any, kind: type | tuple[type, ...], values: tuple[Any, ...]) -> str:
    """Set one value of type ``kind`` (any value when there is none) to one of ``values``."""
    paths = [p for p in _paths(data) if isinstance(_parent(data, p)[p[-1]], kind)]
    path = rng.choice(paths or _paths(data))
    value = rng.choice(values)
    _parent(data, path)[path[-1]] = value
    return f"{path} = {value!r:.40}"


@_with_data
def delete_key(rng: random.Random, data: Any) -> str:
    keys = [p for p in _paths(data) if isinstance(_parent(data, p), dict)]
    path = rng.choice(keys)
    del _parent(data, path)[path[-1]]
    return f"delete {path}"


def _setter(name: str, kind: type | tuple[type, ...], values: tuple[Any, ...]) -> Callable[[random.Random, str], Mutant]:
    """A mutator that sets one value of type ``kind`` to one of ``values``."""

    def fn(rng: random.Random, data: Any) -> str:
        return _set_one(rng, data, kind, values)

    fn.__name__ = name
    return _with_data(fn)


change_type = _setter("change_type", object, OTHER_TYPES)
extreme_number = _setter("extreme_number", (int, float), EXTREME_NUMBERS)
unicode_text = _setter("unicode_text", str, UNICODE)


@_with_data
def every_number(rng: random.Random, data: Any) -> str:
    """One extreme value for every number of the file at once."""
    value = rng.choice(EXTREME_NUMBERS)
    for path in _paths(data):
        parent = _parent(data, path)
        if isinstance(parent[path[-1]], (int, float)) and not isinstance(parent[path[-1]], bool):
            parent[path[-1]] = value
    return f"every number = {value!r:.40}"


@_with_data
def long_list(rng: random.Random, data: Any) -> str:
    lists = [p for p in _paths(data) if isinstance(_parent(data, p)[p[-1]], list)]
    path = rng.choice(lists or _paths(data))
    n = rng.choice((0, 13, 1000, 5000))
    item = rng.choice((1.0, "a", None))
    _parent(data, path)[path[-1]] = [item] * n
    return f"{path} = [{item!r}] * {n}"


def _lines(text: str) -> list[str]:
    return text.splitlines(keepends=True)


def _value_lines(text: str) -> list[int]:
    """Indices of lines of the form ``key: value`` (not comments)."""
    return [i for i, line in enumerate(_lines(text)) if ": " in line and not line.lstrip().startswith("#")] or [0]


def duplicate_key(rng: random.Random, text: str) -> Mutant:
    lines = _lines(text)
    i = rng.choice(_value_lines(text))
    lines.insert(i + 1, lines[i])
    return "".join(lines).encode("utf-8"), f"duplicate line {i + 1}"


def truncate(rng: random.Random, text: str) -> Mutant:
    data = text.encode("utf-8")
    n = rng.randrange(len(data))
    return data[:n], f"truncate at byte {n}"


def flip_bytes(rng: random.Random, text: str) -> Mutant:
    data = bytearray(text.encode("utf-8"))
    flips = rng.randint(1, 8)
    for _ in range(flips):
        data[rng.randrange(len(data))] = rng.randrange(256)
    return bytes(data), f"{flips} random bytes"


def tag_value(rng: random.Random, text: str) -> Mutant:
    lines = _lines(text)
    i = rng.choice(_value_lines(text))
    tag = rng.choice(TAGS)
    key, _, value = lines[i].partition(": ")
    lines[i] = f"{key}: {tag} {value}" if value.strip() else f"{key}: {tag}\n"
    return "".join(lines).encode("utf-8"), f"tag {tag} on line {i + 1}"


def deep_nesting(rng: random.Random, text: str) -> Mutant:
    lines = _lines(text)
    i = rng.choice(_value_lines(text))
    depth = rng.choice((20, 63, 64, 65, 100, 500, 5000))
    open_, close = rng.choice((("[", "]"), ("{a: ", "}")))
    key, _, _ = lines[i].partition(": ")
    lines[i] = f"{key}: {open_ * depth}1{close * depth}\n"
    return "".join(lines).encode("utf-8"), f"nesting {depth} deep on line {i + 1}"


def aliases(rng: random.Random, text: str) -> Mutant:
    lines = _lines(text)
    idx = _value_lines(text)
    i, j = sorted(rng.sample(idx, 2)) if len(idx) > 1 else (idx[0], idx[0])
    key_i, _, value_i = lines[i].partition(": ")
    key_j, _, _ = lines[j].partition(": ")
    kind = rng.choice(("plain", "undefined", "self", "bomb", "merge"))
    if kind == "plain":
        lines[i] = f"{key_i}: &a {value_i}" if value_i.strip() else lines[i]
        lines[j] = f"{key_j}: *a\n"
    elif kind == "undefined":
        lines[j] = f"{key_j}: *nowhere\n"
    elif kind == "self":
        lines[j] = f"{key_j}: &s [*s]\n"
    elif kind == "bomb":
        bomb = "".join(f"b{k}: &b{k} [{', '.join([f'*b{k - 1}'] * 10)}]\n" for k in range(1, 10))
        lines.insert(0, "b0: &b0 [lol, lol, lol, lol, lol, lol, lol, lol, lol, lol]\n" + bomb)
    else:
        lines.insert(0, "defaults: &d {x: 1}\n<<: *d\n")
    return "".join(lines).encode("utf-8"), f"alias ({kind}) lines {i + 1}, {j + 1}"


#: Every mutator; the test draws from these with its seed.
MUTATORS: tuple[Callable[[random.Random, str], Mutant], ...] = (
    delete_key, change_type, extreme_number, every_number, unicode_text, long_list,
    duplicate_key, truncate, flip_bytes, tag_value, deep_nesting, aliases,
)


def mutants(text: str, seed: str, n: int) -> list[Mutant]:
    """``n`` mutants of ``text``, the same for the same ``seed``; every mutator is used in turn."""
    rng = random.Random(seed)
    out = []
    for k in range(n):
        mutator = MUTATORS[k % len(MUTATORS)]
        data, what = mutator(rng, text)
        out.append((data, f"{mutator.__name__}: {what}"))
    return out
