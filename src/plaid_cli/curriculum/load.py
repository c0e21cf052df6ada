"""Read a curriculum YAML file into a validated :class:`~.schema.Curriculum`, keeping the
line and column of every key and value so that every error can say where it is.

PyYAML's composed node tree carries positions that the constructed Python data has lost,
so the loader composes the tree once, builds a :class:`SourceMap` from it (path of keys
and indexes -> position) and constructs the data from the same tree. Pydantic's error
``loc`` tuples are paths of the same shape, so they map straight back to positions
(:mod:`.source` turns them into messages). The walk that builds the map goes through every
alias as the data will be read, so it also bounds what a file may expand to: an alias bomb
is refused, at an alias, before its data is built.

Errors are :class:`~plaid_cli.errors.ConfigError` with one paragraph of the form
``curricula/plaid.yaml:12:5: step 'incline' field 'learn.from': unknown step 'flatt'``.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from ..errors import ConfigError
from ..limits import EXTENDS_DEPTH_MAX, NAME_PATTERN, YAML_VALUES_MAX
from .schema import Curriculum
from .source import FormError, Loc, Locator, SourceMap, describe_loc, explain_validation


# ----------------------------------------------------------------------------------------
# YAML with positions
# ----------------------------------------------------------------------------------------
def _mark(m: Any) -> tuple[int, int]:
    return (m.line + 1, m.column + 1)


class _Loader(yaml.SafeLoader):
    """A SafeLoader that keeps where each alias is. The composed tree holds an alias as
    its anchor's node itself (whose marks are the anchor's), so the alias's own position
    is kept here, by (id of the parent node, index in a sequence or id of the key node)."""

    def __init__(self, stream: str):
        super().__init__(stream)
        self.aliases: dict[tuple[int, int], tuple[int, int]] = {}

    def compose_node(self, parent: Any, index: Any) -> Any:
        if parent is not None and index is not None and self.check_event(yaml.AliasEvent):
            at = index if isinstance(index, int) else id(index)
            self.aliases[(id(parent), at)] = _mark(self.peek_event().start_mark)
        return super().compose_node(parent, index)


class _Walk:
    """Builds the SourceMap of a composed tree, walking it as the constructed data will
    be read: through every alias and merge, each time it is used.

    That is also what validating the data costs, and a few hundred bytes of nested
    aliases expand to billions of values, so the walk counts the values it visits and
    refuses the document past :data:`~plaid_cli.limits.YAML_VALUES_MAX`, at the outermost
    alias being expanded, before any data is constructed.
    """

    def __init__(self, file: str, src: SourceMap, aliases: dict):
        self.file, self.src, self.aliases = file, src, aliases
        self.count = 0
        self.dups: list = []
        self.path: set[int] = set()  # the nodes on the current path (an alias may loop)
        self._keys: dict[int, Any] = {}
        self._key_loader = yaml.SafeLoader("")

    def node(self, node: yaml.Node, loc: Loc, via: tuple | None, record: bool) -> None:
        """Walk ``node`` at ``loc``; ``via``: (position, loc) of the outermost alias on the
        path; ``record``: put positions in the map (not for merged-in keys, which keep
        their anchor's positions)."""
        if id(node) in self.path:
            return
        self.count += 1
        if self.count > YAML_VALUES_MAX:
            raise self._too_large(loc, via, node)
        self.path.add(id(node))
        if isinstance(node, yaml.MappingNode):
            self._mapping(node, loc, via, record)
        elif isinstance(node, yaml.SequenceNode):
            for i, item in enumerate(node.value):
                if record:
                    self.src.values[loc + (i,)] = _mark(item.start_mark)
                self.node(item, loc + (i,), self._via(via, node, i, loc + (i,)), record)
        self.path.discard(id(node))

    def _mapping(self, node: yaml.MappingNode, loc: Loc, via: tuple | None,
                 record: bool) -> None:
        names: dict[Any, tuple[int, int]] = {}
        for knode, vnode in node.value:
            if knode.tag == "tag:yaml.org,2002:merge":
                # `<<: *anchor` adds the anchor's keys here: counted, not located
                at = loc + ("<<",)
                self.node(vnode, at, self._via(via, node, id(knode), at), False)
                continue
            name = self._key(knode)
            if record:
                if name in names:
                    # YAML keeps the last silently; a repeated key is almost always a mistake
                    self.dups.append((loc + (name,), _mark(knode.start_mark), names[name][0]))
                    continue
                names[name] = _mark(knode.start_mark)
                self.src.keys[loc + (name,)] = _mark(knode.start_mark)
                self.src.values[loc + (name,)] = _mark(vnode.start_mark)
            self.node(vnode, loc + (name,), self._via(via, node, id(knode), loc + (name,)),
                      record)

    def _via(self, via: tuple | None, parent: yaml.Node, at: int, loc: Loc) -> tuple | None:
        if via is not None:
            return via
        mark = self.aliases.get((id(parent), at))
        return None if mark is None else (mark, loc)

    def _key(self, knode: yaml.Node) -> Any:
        # Keys are looked up the way the constructed dict spells them; for scalars that is
        # the resolved value (`1:` is the int 1), which is also what pydantic puts in `loc`.
        # Aliased mappings share their key nodes, so each is resolved once.
        if id(knode) not in self._keys:
            key: Any = f"<{type(knode).__name__}>"
            if isinstance(knode, yaml.ScalarNode):
                try:
                    key = self._key_loader.construct_object(knode)  # type: ignore[arg-type]
                except Exception:  # noqa: BLE001 - an odd key is reported later by validation
                    key = knode.value
            self._keys[id(knode)] = key
        return self._keys[id(knode)]

    def _too_large(self, loc: Loc, via: tuple | None, node: yaml.Node) -> ConfigError:
        if via is None:
            line, col = _mark(node.start_mark)
            return ConfigError(
                f"{self.file}:{line}:{col}: {describe_loc(loc, None)}: the document has "
                f"more than {YAML_VALUES_MAX:,} values; a curriculum is never this large")
        (line, col), at = via
        return ConfigError(
            f"{self.file}:{line}:{col}: {describe_loc(at, None)}: with this alias the "
            f"document expands to more than {YAML_VALUES_MAX:,} values (aliases and merges "
            "expanded); a curriculum is never this large: is it an alias bomb?")


def parse_yaml(text: str, file: str) -> tuple[Any, SourceMap]:
    """The document's data and its source map; YAML errors become ConfigError."""
    src = SourceMap(file)
    try:
        loader = _Loader(text)
        try:
            node = loader.get_single_node()
            if node is None:
                return None, src
            walk = _Walk(file, src, loader.aliases)
            walk.node(node, (), None, True)
            dups = walk.dups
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
def _document(text: str, file: str) -> tuple[dict, SourceMap]:
    data, src = parse_yaml(text, file)
    if data is None:
        raise ConfigError(f"{file}:1:1: the curriculum is empty; it needs at least `version: 1`")
    if not isinstance(data, dict):
        raise ConfigError(
            f"{file}:1:1: a curriculum is a mapping of keys (version, tasks, steps...), "
            f"not a {type(data).__name__}"
        )
    return data, src


def _merged(base: Any, mine: Any) -> Any:
    """``mine`` over ``base``: mappings merge key by key, anything else is replaced."""
    if not (isinstance(base, dict) and isinstance(mine, dict)):
        return mine
    out = dict(base)
    for k, v in mine.items():
        out[k] = _merged(base[k], v) if k in base else v
    return out


def _extend(data: dict, src: SourceMap, path: Path | None,
            chain: tuple[Path, ...] = ()) -> tuple[dict, SourceMap]:
    """The document with the file it ``extends:`` (and that file's own base) merged under
    it: every key of the base that this file does not give, mappings merged key by key
    (``defaults``, ``tasks``, ``budgets``, ``overrides``...), lists replaced; the base's
    ``name`` is not inherited. Each path stays located in the file that gives it."""
    if "extends" not in data:
        return data, src
    ext = data["extends"]
    where = src.where(("extends",))
    if not isinstance(ext, str) or not ext.endswith((".yaml", ".yml")):
        raise ConfigError(f"{where}: field 'extends': a curriculum file to extend (a .yaml "
                          f"path, relative to this file's folder); got {ext!r}")
    if path is None:
        raise ConfigError(f"{where}: field 'extends': only a curriculum file can extend "
                          "another (this text has no folder to find it from)")
    base_path = path.parent / ext
    here = path.resolve()
    if base_path.resolve() in (*chain, here):
        names = " -> ".join(str(p) for p in (*chain, here, base_path.resolve()))
        raise ConfigError(f"{where}: field 'extends': {ext!r} extends this file again "
                          f"({names}); a curriculum cannot extend itself")
    if len(chain) >= EXTENDS_DEPTH_MAX:
        raise ConfigError(f"{where}: field 'extends': more than {EXTENDS_DEPTH_MAX} files "
                          "extend one another; flatten the chain")
    try:
        text = base_path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{where}: field 'extends': no such curriculum file {base_path}") \
            from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{where}: field 'extends': cannot read {base_path} "
                          f"({getattr(exc, 'strerror', None) or exc})") from None
    base, base_src = _document(text, str(base_path))
    base, base_src = _extend(base, base_src, base_path, (*chain, here))
    base.pop("name", None)
    mine = {k: v for k, v in data.items() if k != "extends"}
    merged = _merged(base, mine)
    return merged, src.under(base_src, merged)


def loads(text: str, name: str | None = None, file: str | None = None,
          path: Path | None = None) -> Curriculum:
    """Parse and validate a curriculum from YAML text.

    ``name`` is the curriculum's name when the text gives no ``name:`` (a file's stem);
    ``file`` is what error messages call the source (default ``name``, or
    ``<curriculum>``); ``path``, the file the text was read from, is where an
    ``extends:`` is found from. Raises ConfigError.
    """
    file = file or name or "<curriculum>"
    data, src = _document(text, file)
    data, src = _extend(data, src, path)
    if "name" not in data:
        if name is None or not re.fullmatch(NAME_PATTERN, name):
            # the name names the run directory, so a file called `...yaml` cannot lend it
            given = "" if name is None else f"the file's stem {name!r} is not a plain name, so "
            raise ConfigError(f"{file}:1:1: the curriculum: {given}give it a `name:` (a "
                              "letter or digit, then letters, digits, '.', '_' or '-')")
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
    return loads(text, name=path.stem, file=str(path), path=path)

