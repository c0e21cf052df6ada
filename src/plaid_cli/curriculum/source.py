"""Where things are in a curriculum file, and errors that say so.

Every problem the curriculum package reports is a :class:`~plaid_cli.errors.ConfigError`
of one paragraph that starts with ``file:line:col`` and names the step and field:
``curricula/plaid.yaml:12:5: step 'incline' field 'learn.from': unknown step 'flatt'
(did you mean 'flat'?)``. This module holds what every stage shares for that: the
:class:`SourceMap` (path of keys and indexes -> position), the :class:`Locator` that turns
a path into such a message, :func:`did_you_mean`, and :func:`explain_validation`, which
collects pydantic's errors into one message. It imports nothing else of the package.
"""

from __future__ import annotations

import difflib
import types
from dataclasses import dataclass, field
from typing import Annotated, Any, Iterable, Union, get_args, get_origin

from pydantic import BaseModel, ValidationError

from ..errors import ConfigError

Loc = tuple[Any, ...]
"""A path into the document: mapping keys and sequence indexes, like pydantic's ``loc``."""

MAX_PROBLEMS = 5
"""How many problems one validation error lists before ``; and N more``."""


@dataclass
class SourceMap:
    """Where each key and value of a YAML document is: 1-based (line, column).

    ``keys[path]`` is the position of the mapping key that ends ``path``; ``values[path]``
    is the position of the value at ``path`` (a mapping value or a sequence item).
    """

    file: str
    keys: dict[Loc, tuple[int, int]] = field(default_factory=dict)
    values: dict[Loc, tuple[int, int]] = field(default_factory=dict)
    #: for a document merged from several files (``extends:``): the file of each path
    #: that another file than ``file`` gave
    files: dict[Loc, str] = field(default_factory=dict)

    def _find(self, loc: Iterable[Any], key: bool) -> tuple[Loc, tuple[int, int]]:
        loc = tuple(loc)
        while True:
            table = (self.keys, self.values) if key else (self.values, self.keys)
            for t in table:
                if loc in t:
                    return loc, t[loc]
            if not loc:
                return (), (1, 1)
            loc = loc[:-1]

    def position(self, loc: Iterable[Any], key: bool = False) -> tuple[int, int]:
        """The position of ``loc``, or of its nearest ancestor that exists in the file.

        ``key=True`` prefers the key's position (for "unknown key" errors); otherwise the
        value's (for "wrong value" errors).
        """
        return self._find(loc, key)[1]

    def where(self, loc: Iterable[Any], key: bool = False) -> str:
        found, (line, col) = self._find(loc, key)
        return f"{self.files.get(found, self.file)}:{line}:{col}"

    def under(self, base: "SourceMap", data: Any) -> "SourceMap":
        """This file's map over ``base``'s (the file it extends): each path is located in
        the file that gives it in ``data``, the merged document; where this file gives a
        value that is not a mapping, nothing of ``base`` under that path is kept."""
        out = SourceMap(self.file)
        replaced = [loc for loc in self.values
                    if not isinstance(_at(data, loc), dict)]

        def shadowed(loc: Loc) -> bool:
            return any(loc[:len(r)] == r and len(loc) > len(r) for r in replaced)

        for table, mine, theirs in ((out.keys, self.keys, base.keys),
                                    (out.values, self.values, base.values)):
            for loc, pos in theirs.items():
                if not shadowed(loc) and loc not in mine:
                    table[loc] = pos
                    out.files[loc] = base.files.get(loc, base.file)
            for loc, pos in mine.items():
                table[loc] = pos
                if loc in self.files:
                    out.files[loc] = self.files[loc]
        return out


def _at(data: Any, loc: Loc) -> Any:
    """The value at ``loc`` in ``data`` (None where the path does not exist)."""
    for part in loc:
        if isinstance(data, dict) and part in data:
            data = data[part]
        elif isinstance(data, list) and isinstance(part, int) and 0 <= part < len(data):
            data = data[part]
        else:
            return None
    return data


def dotted(loc: Iterable[Any]) -> str:
    """``learn.tasks[1]`` for the path ``("learn", "tasks", 1)``."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out


def undotted(fld: str) -> list[Any]:
    """The path of a dotted field name: ``learn.tasks[1]`` -> ``["learn", "tasks", 1]``."""
    out: list[Any] = []
    for part in fld.split("."):
        if "[" in part:
            name, _, idx = part.partition("[")
            out.append(name)
            out.append(int(idx.rstrip("]")))
        elif part:
            out.append(part)
    return out


def describe_loc(loc: Loc, data: Any) -> str:
    """``step 'incline' field 'learn.from'`` for a path into ``steps``, else ``field 'a.b'``.

    ``data`` is the raw document, used to find the id of the step a path points into.
    """
    loc = tuple(loc)
    if len(loc) >= 2 and loc[0] == "steps" and isinstance(loc[1], int):
        sid = None
        steps = data.get("steps") if isinstance(data, dict) else None
        if isinstance(steps, list) and 0 <= loc[1] < len(steps):
            item = steps[loc[1]]
            if isinstance(item, dict) and isinstance(item.get("id"), str):
                sid = item["id"]
        who = f"step {sid!r}" if sid is not None else f"step #{loc[1] + 1}"
        rest = dotted(loc[2:])
        return f"{who} field {rest!r}" if rest else who
    if not loc:
        return "the curriculum"
    return f"field {dotted(loc)!r}"


def format_error(src: SourceMap, data: Any, loc: Loc, message: str, key: bool = False) -> str:
    return f"{src.where(loc, key)}: {describe_loc(loc, data)}: {message}"


def did_you_mean(word: Any, choices: Iterable[str]) -> str:
    """`` (did you mean 'flat'?)`` when a choice is close to ``word``, else ``""``."""
    if not isinstance(word, str):
        return ""
    close = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


# ----------------------------------------------------------------------------------------
# located errors
# ----------------------------------------------------------------------------------------
@dataclass
class Site:
    """Where a step came from: its id and the path of its definition in the file."""

    id: str
    loc: tuple  # ("steps", i) for an explicit step, ("order", i) / ("strategy",) expanded
    explicit: bool


class FormError(ConfigError):
    """A problem across keys at ``loc`` (a path), raised by a schema check that cannot
    know the file; whoever holds the :class:`SourceMap` locates it with
    :meth:`Locator.field`. Unlocated, it reads ``field 'a.b': message``."""

    def __init__(self, loc: Loc, message: str, key: bool = False):
        self.loc, self.message, self.key = tuple(loc), message, key
        super().__init__(f"{_field_label(self.loc)}: {message}")


def _field_label(loc: Loc) -> str:
    return "field " + repr(dotted(loc)) if loc else "the curriculum"


class Locator:
    """Makes located ConfigErrors for one curriculum: ``file:line:col: who: message``."""

    def __init__(self, src: SourceMap):
        self.src = src

    @classmethod
    def of(cls, cur: Any) -> "Locator":
        """For a validated curriculum: its loader's source map, or ``<name>`` without one."""
        return cls(cur._source or SourceMap(f"<{cur.name}>"))

    def at(self, loc: tuple, label: str, msg: str, key: bool = False) -> ConfigError:
        return ConfigError(f"{self.src.where(loc, key)}: {label}: {msg}")

    def field(self, loc: tuple, msg: str, key: bool = False) -> ConfigError:
        return self.at(loc, _field_label(loc), msg, key)

    def form(self, exc: FormError) -> ConfigError:
        return self.field(exc.loc, exc.message, exc.key)

    def step(self, site: Site, fld: str, msg: str) -> ConfigError:
        # An expanded step points at the strategy line that made it but still names the
        # step and field it would have in explicit form.
        loc = site.loc + tuple(undotted(fld)) if site.explicit else site.loc
        label = f"step {site.id!r}" + (f" field {fld!r}" if fld else "")
        return self.at(loc, label, msg)


# ----------------------------------------------------------------------------------------
# pydantic errors -> located messages
# ----------------------------------------------------------------------------------------
def explain_validation(
    err: ValidationError, model: type[BaseModel], data: Any, src: SourceMap
) -> ConfigError:
    """One ConfigError naming, for each problem, file:line:col, the step and the field."""
    parts = []
    for e in err.errors(include_url=False):
        # pydantic adds "[key]" for a bad dict key and validator names for wrapped types
        loc = tuple(p for p in e["loc"] if not (isinstance(p, str) and (
            p.startswith("function-") or p == "[key]")))
        kind = e["type"]
        if kind == "extra_forbidden":
            allowed = _model_keys(model, loc[:-1]) or []
            hint = did_you_mean(loc[-1], allowed)
            expected = f"; expected one of {', '.join(allowed)}" if allowed else ""
            msg = f"unknown key {loc[-1]!r}{hint}{expected}"
            parts.append(format_error(src, data, loc, msg, key=True))
        elif kind == "missing":
            msg = f"missing required key {loc[-1]!r}"
            parts.append(format_error(src, data, loc[:-1], msg, key=False))
        else:
            msg = _plain(kind, e["msg"])
            if "input" in e and kind not in ("value_error",) and not kind.startswith("plaid_"):
                msg += f"; got {type(e['input']).__name__} {_short(e['input'])}"
            parts.append(format_error(src, data, loc, msg))
    # One paragraph: the first few problems, in pydantic's (document) order.
    parts = list(dict.fromkeys(parts))
    more = f"; and {len(parts) - MAX_PROBLEMS} more" if len(parts) > MAX_PROBLEMS else ""
    return ConfigError("; ".join(parts[:MAX_PROBLEMS]) + more)


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _arms(tp: Any) -> list[Any]:
    """The concrete types behind Optional / Union / Annotated."""
    origin = get_origin(tp)
    if origin is Annotated:
        return _arms(get_args(tp)[0])
    if origin is Union or origin is types.UnionType:
        return [a for arg in get_args(tp) for a in _arms(arg)]
    return [] if tp is type(None) else [tp]


def _model_keys(model: type[BaseModel], loc: Loc) -> list[str] | None:
    """The keys allowed where ``loc`` points (for "unknown key" hints), if known."""
    types_here: list[Any] = [model]
    for part in loc:
        nxt: list[Any] = []
        for arm in (a for t in types_here for a in _arms(t)):
            origin = get_origin(arm)
            if isinstance(arm, type) and issubclass(arm, BaseModel) and isinstance(part, str):
                for name, f in arm.model_fields.items():
                    if (f.alias or name) == part:
                        nxt.append(f.annotation)
            elif origin in (list, tuple) and isinstance(part, int):
                nxt.append(get_args(arm)[0])
            elif origin is dict:
                nxt.append(get_args(arm)[1])
        types_here = nxt
    for arm in (a for t in types_here for a in _arms(t)):
        if isinstance(arm, type) and issubclass(arm, BaseModel):
            return [f.alias or n for n, f in arm.model_fields.items()]
    return None


_EXPECTED = {
    "dict_type": "expected a mapping", "model_type": "expected a mapping",
    "model_attributes_type": "expected a mapping", "list_type": "expected a list",
    "string_type": "expected a string", "int_type": "expected an integer",
    "float_type": "expected a number", "bool_type": "expected true or false",
}


def _plain(kind: str, msg: str) -> str:
    """pydantic's message in the curriculum's words (no Python class names)."""
    if kind in _EXPECTED:
        return _EXPECTED[kind]
    if msg.startswith("Value error, "):
        msg = msg[len("Value error, "):]
    return msg.replace("Input should be", "expected")
