"""Read a curriculum YAML file into a validated :class:`~.schema.Curriculum`, keeping the
line and column of every key and value so that every error can say where it is.

PyYAML's composed node tree carries positions that the constructed Python data has lost,
so the loader composes the tree once, builds a :class:`SourceMap` from it (path of keys
and indexes -> position) and constructs the data from the same tree. Pydantic's error
``loc`` tuples are paths of the same shape, so they map straight back to positions.

Errors are :class:`~plaid_cli.errors.ConfigError` with one paragraph of the form
``curricula/plaid.yaml:12:5: step 'incline' field 'learn.from': unknown step 'flatt'``.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

import yaml
from pydantic import BaseModel, ValidationError

from ..errors import ConfigError

Loc = tuple[Any, ...]


@dataclass
class SourceMap:
    """Where each key and value of a YAML document is: 1-based (line, column).

    ``keys[path]`` is the position of the mapping key that ends ``path``; ``values[path]``
    is the position of the value at ``path`` (a mapping value or a sequence item).
    """

    file: str
    keys: dict[Loc, tuple[int, int]] = field(default_factory=dict)
    values: dict[Loc, tuple[int, int]] = field(default_factory=dict)

    def position(self, loc: Iterable[Any], key: bool = False) -> tuple[int, int]:
        """The position of ``loc``, or of its nearest ancestor that exists in the file.

        ``key=True`` prefers the key's position (for "unknown key" errors); otherwise the
        value's (for "wrong value" errors).
        """
        loc = tuple(loc)
        while True:
            table = (self.keys, self.values) if key else (self.values, self.keys)
            for t in table:
                if loc in t:
                    return t[loc]
            if not loc:
                return (1, 1)
            loc = loc[:-1]

    def where(self, loc: Iterable[Any], key: bool = False) -> str:
        line, col = self.position(loc, key)
        return f"{self.file}:{line}:{col}"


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
        rest = _dotted(loc[2:])
        return f"{who} field {rest!r}" if rest else who
    if not loc:
        return "the curriculum"
    return f"field {_dotted(loc)!r}"


def _dotted(loc: Iterable[Any]) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out


def format_error(src: SourceMap, data: Any, loc: Loc, message: str, key: bool = False) -> str:
    return f"{src.where(loc, key)}: {describe_loc(loc, data)}: {message}"


def did_you_mean(word: Any, choices: Iterable[str]) -> str:
    """`` (did you mean 'flat'?)`` when a choice is close to ``word``, else ``""``."""
    if not isinstance(word, str):
        return ""
    close = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


# ----------------------------------------------------------------------------------------
# YAML with positions
# ----------------------------------------------------------------------------------------
def _mark(m: Any) -> tuple[int, int]:
    return (m.line + 1, m.column + 1)


def _walk(node: yaml.Node, loc: Loc, src: SourceMap, seen: set[int], dups: list) -> None:
    # Aliases share node objects; walking one twice is harmless but a self-referencing
    # alias would recurse forever, hence `seen` on the current path.
    if id(node) in seen:
        return
    seen = seen | {id(node)}
    if isinstance(node, yaml.MappingNode):
        names: dict[Any, tuple[int, int]] = {}
        for knode, vnode in node.value:
            if knode.tag == "tag:yaml.org,2002:merge":
                continue  # `<<: *anchor` merges; its keys keep their anchor's positions
            name = _scalar_key(knode)
            if name in names:
                # YAML keeps the last silently; a repeated key is almost always a mistake
                dups.append((loc + (name,), _mark(knode.start_mark), names[name][0]))
                continue
            names[name] = _mark(knode.start_mark)
            src.keys[loc + (name,)] = _mark(knode.start_mark)
            src.values[loc + (name,)] = _mark(vnode.start_mark)
            _walk(vnode, loc + (name,), src, seen, dups)
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            src.values[loc + (i,)] = _mark(item.start_mark)
            _walk(item, loc + (i,), src, seen, dups)


def _scalar_key(knode: yaml.Node) -> Any:
    # Keys are looked up the way the constructed dict spells them; for scalars that is the
    # resolved value (`1:` is the int 1), which is also what pydantic puts in `loc`.
    if isinstance(knode, yaml.ScalarNode):
        try:
            return yaml.SafeLoader("").construct_object(knode)  # type: ignore[arg-type]
        except Exception:  # noqa: BLE001 - an odd key is reported later by validation
            return knode.value
    return f"<{type(knode).__name__}>"


def parse_yaml(text: str, file: str) -> tuple[Any, SourceMap]:
    """The document's data and its source map; YAML errors become ConfigError."""
    src = SourceMap(file)
    try:
        loader = yaml.SafeLoader(text)
        try:
            node = loader.get_single_node()
            if node is None:
                return None, src
            dups: list = []
            _walk(node, (), src, set(), dups)
            data = loader.construct_document(node)
        finally:
            loader.dispose()
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f"{file}:{mark.line + 1}:{mark.column + 1}" if mark else file
        what = "; ".join(p for p in (exc.context, exc.problem) if p)
        raise ConfigError(f"{where}: invalid YAML: {what}") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{file}: invalid YAML: {exc}") from None
    except RecursionError:
        raise ConfigError(f"{file}: invalid YAML: the document is nested too deeply") from None
    if dups:
        loc, (line, col), first = dups[0]
        raise ConfigError(
            f"{file}:{line}:{col}: {describe_loc(loc, data)}: duplicate key {loc[-1]!r} "
            f"(first given at line {first}); give each key once"
        )
    return data, src


# ----------------------------------------------------------------------------------------
# pydantic errors -> located messages
# ----------------------------------------------------------------------------------------
def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _arms(tp: Any) -> list[Any]:
    """The concrete types behind Optional / Union / Annotated."""
    import types
    from typing import Annotated, Union, get_args, get_origin

    origin = get_origin(tp)
    if origin is Annotated:
        return _arms(get_args(tp)[0])
    if origin is Union or origin is types.UnionType:
        return [a for arg in get_args(tp) for a in _arms(arg)]
    return [] if tp is type(None) else [tp]


def _model_keys(model: type[BaseModel], loc: Loc) -> list[str] | None:
    """The keys allowed where ``loc`` points (for "unknown key" hints), if known."""
    from typing import get_args, get_origin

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


MAX_PROBLEMS = 5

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


# ----------------------------------------------------------------------------------------
# entry points
# ----------------------------------------------------------------------------------------
def loads(text: str, name: str = "<curriculum>", file: str | None = None):
    """Parse and validate a curriculum from YAML text.

    ``name`` is the curriculum's default name (a file's stem); ``file`` is what error
    messages call the source (default ``name``). Raises ConfigError.
    """
    file = file or name
    data, src = parse_yaml(text, file)
    if data is None:
        raise ConfigError(f"{file}:1:1: the curriculum is empty; it needs at least `version: 1`")
    if not isinstance(data, dict):
        raise ConfigError(
            f"{file}:1:1: a curriculum is a mapping of keys (version, tasks, steps...), "
            f"not a {type(data).__name__}"
        )
    if "name" not in data:
        data = {"name": name, **data}
    return validate_curriculum(data, src)


def validate_curriculum(data: dict, src: SourceMap) -> "Curriculum":
    """A parsed curriculum mapping, validated; errors located through ``src``."""
    from .schema import Curriculum

    try:
        cur = Curriculum.model_validate(data)
    except ValidationError as err:
        raise explain_validation(err, Curriculum, data, src) from None
    cur._source = src
    cur._raw = data
    from .compile import check_form

    check_form(cur)  # steps-or-strategy, budget presets: checks across keys
    return cur


def load_curriculum(path: str | Path):
    """Read and validate the curriculum file at ``path`` (errors name the file as given)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such curriculum file") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: the file is not UTF-8 text ({exc.reason})") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read the curriculum ({exc.strerror})") from None
    return loads(text, name=path.stem, file=str(path))

