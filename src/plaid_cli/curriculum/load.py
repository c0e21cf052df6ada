"""Read a curriculum YAML file into a validated :class:`~.schema.Curriculum`, keeping the
line and column of every key and value so that every error can say where it is.

PyYAML's composed node tree carries positions that the constructed Python data has lost,
so the loader composes the tree once, builds a :class:`SourceMap` from it (path of keys
and indexes -> position) and constructs the data from the same tree. Pydantic's error
``loc`` tuples are paths of the same shape, so they map straight back to positions
(:mod:`.source` turns them into messages).

Errors are :class:`~plaid_cli.errors.ConfigError` with one paragraph of the form
``curricula/plaid.yaml:12:5: step 'incline' field 'learn.from': unknown step 'flatt'``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from ..errors import ConfigError
from .schema import Curriculum
from .source import FormError, Loc, Locator, SourceMap, describe_loc, explain_validation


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
# entry points
# ----------------------------------------------------------------------------------------
def loads(text: str, name: str = "<curriculum>", file: str | None = None) -> Curriculum:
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


def validate_curriculum(data: dict, src: SourceMap) -> Curriculum:
    """A parsed curriculum mapping, validated; errors located through ``src``."""
    try:
        cur = Curriculum.model_validate(data)
    except ValidationError as err:
        raise explain_validation(err, Curriculum, data, src) from None
    except FormError as exc:  # steps-or-strategy, budget presets: checks across keys
        raise Locator(src).form(exc) from None
    cur._source = src
    cur._raw = data
    return cur


def load_curriculum(path: str | Path) -> Curriculum:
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

