"""What plaid ships besides its code: the built-in curricula and the shipped policies.

In a checkout they are the repository's ``curricula/`` and ``models/`` folders. A wheel
carries them as the data-only packages ``plaid_cli.shipped_curricula`` (every
``curricula/*.yaml``) and ``plaid_cli.shipped_models`` (``flat.pt`` and ``plaid.pt`` only;
pyproject.toml maps the folders). An editable install's finder maps no data folder, so the
checkout's folders are looked for second.

Two things use them:

- ``plaid run|plan|validate NAME``: a curriculum argument that is no file but the stem of
  a built-in curriculum (``plaid run quickstart``) is that file (:func:`curriculum_path`);
- a built-in curriculum reads its inputs relative to the working directory
  (``models/flat.pt``); when such a file is missing there and is a shipped policy, it is
  written from the shipped copy, after the artifact checks (layout, content hash)
  (:func:`provide_inputs`), so a wheel's ``plaid run quickstart`` works from an empty folder.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import Callable

from . import fileio
from .errors import ArtifactError, ConfigError

_CHECKOUT = Path(__file__).resolve().parents[2]


def _folder(package: str, checkout_name: str, probe: str) -> Path | None:
    """The installed data package's folder, else the checkout's; None when neither has
    ``probe``."""
    try:
        spec = importlib.util.find_spec(package)
    except (ImportError, ValueError):
        spec = None
    places = list(spec.submodule_search_locations or []) if spec is not None else []
    for place in [*map(Path, places), _CHECKOUT / checkout_name]:
        if (place / probe).is_file():
            return place
    return None


def curricula_dir() -> Path | None:
    """Where the built-in curricula are (None: a broken install)."""
    return _folder("plaid_cli.shipped_curricula", "curricula", "quickstart.yaml")


def models_dir() -> Path | None:
    """Where the shipped policies are (None: a broken install)."""
    return _folder("plaid_cli.shipped_models", "models", "flat.pt")


def builtin_curricula() -> dict[str, Path]:
    """Every built-in curriculum by its file's stem."""
    d = curricula_dir()
    return {} if d is None else {p.stem: p for p in sorted(d.glob("*.yaml"))}


def curriculum_path(arg: Path) -> tuple[Path, bool]:
    """The file ``arg`` names, and whether it is a built-in curriculum named by its stem.

    An existing file, or anything that looks like a path (a folder part or a suffix), is
    taken as given (a missing one is reported by the loader, naming it). A bare name is a
    built-in curriculum; an unknown bare name is a ConfigError listing the built-in ones."""
    if arg.exists() or arg.suffix or len(arg.parts) != 1:
        return arg, False
    known = builtin_curricula()
    if arg.name in known:
        return known[arg.name], True
    from .curriculum.source import did_you_mean

    raise ConfigError(f"{arg}: no such curriculum file, and no built-in curriculum of that "
                      f"name{did_you_mean(arg.name, known)}; built-in curricula: "
                      f"{', '.join(known) or 'none (this installation has no curricula/)'}"
                      " — or give a YAML file's path")


def provide_inputs(paths: list[Path], root: Path,
                   notice: Callable[[str], None] | None = None) -> list[Path]:
    """Write each missing ``models/<file>`` among ``paths`` (relative to ``root``) that
    plaid ships, from the shipped copy; returns the files written. A shipped copy that
    fails the artifact checks (layout, content hash) is refused (ArtifactError), and
    nothing is written for it."""
    from .policy import artifact

    shipped = models_dir()
    written: list[Path] = []
    for rel in paths:
        if rel.is_absolute() or rel.parts[:1] != ("models",) or len(rel.parts) != 2:
            continue
        target = root / rel
        source = None if shipped is None else shipped / rel.name
        if target.exists() or source is None or not source.is_file() \
                or source.resolve() == target.resolve():
            continue
        data = source.read_bytes()
        try:  # the layout and content hash of the shipped copy, before it is used
            artifact.read_manifest(source)
        except ArtifactError as e:
            raise ArtifactError(f"the shipped copy of {rel} cannot be used ({e}); "
                                "reinstall plaid") from None
        fileio.write_bytes(target, data)
        written.append(rel)
        if notice is not None:
            notice(f"{rel} was missing; wrote plaid's shipped copy of it (from {source})")
    return written
