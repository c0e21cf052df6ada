"""The shape of the code under src/, read as text (nothing here imports the package):
no import cycle among its modules, the layers import only downwards, nothing imports the
CLI, no function longer than 60 lines unless it says why, and no block of 6 or more lines
copied within src/."""

from __future__ import annotations

import ast
import re
import shutil
import subprocess
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
PACKAGE = "plaid_cli"
MAX_FUNCTION_LINES = 60
#: how a long function says why: a docstring sentence that starts with these words
LONG_MARKER = "Long because"


def modules() -> dict[str, Path]:
    """Dotted module name -> file, for every module of the package (a package is its
    ``__init__.py``)."""
    out = {}
    for f in sorted((SRC / PACKAGE).rglob("*.py")):
        parts = list(f.relative_to(SRC).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = f
    return out


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def import_time_nodes(body: list[ast.stmt]):
    """The import statements that run when the module is imported: the module's own
    statements, also inside ``if``/``try``/``with`` blocks and class bodies, but not
    inside functions (those imports are lazy: they run when the function is first
    called, after every module-level import has finished, so they cannot make an import
    cycle) nor under ``if TYPE_CHECKING:`` (never run)."""
    for node in body:
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node
        elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        elif isinstance(node, ast.If):
            if not _is_type_checking(node.test):
                yield from import_time_nodes(node.body)
            yield from import_time_nodes(node.orelse)
        elif isinstance(node, ast.Try):
            for block in (node.body, node.orelse, node.finalbody,
                          *(h.body for h in node.handlers)):
                yield from import_time_nodes(block)
        elif isinstance(node, (ast.With, ast.ClassDef, ast.For, ast.While)):
            yield from import_time_nodes(node.body)


def all_import_nodes(tree: ast.Module):
    return (n for n in ast.walk(tree) if isinstance(n, (ast.Import, ast.ImportFrom)))


def imported_modules(name: str, path: Path, nodes, known: set[str]) -> set[str]:
    """The package's modules that these import statements of module ``name`` import.

    An edge goes to the module named: ``from .a import b`` imports ``a`` (and ``a.b``
    where that is a submodule), ``from . import b`` imports the submodule ``b`` (or the
    package itself where ``b`` is a name in its ``__init__``). The parent packages that
    Python initialises on the way are not counted: a package's ``__init__`` importing its
    own submodules, which import their siblings, is the normal layout, not a cycle.
    """
    is_package = path.name == "__init__.py"
    here = name if is_package else name.rpartition(".")[0]
    out: set[str] = set()
    for node in nodes:
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name in known)
            continue
        if node.level:
            base = here.split(".")
            base = base[: len(base) - (node.level - 1)]
            target = ".".join(base + ([node.module] if node.module else []))
        else:
            target = node.module or ""
        if not (target == PACKAGE or target.startswith(PACKAGE + ".")):
            continue
        subs = {f"{target}.{a.name}" for a in node.names} & known
        out.update(subs)
        if target in known and len(subs) < len(node.names):
            out.add(target)
    out.discard(name)
    return out


def import_graph(lazy: bool = False) -> dict[str, set[str]]:
    """Module -> the package's modules it imports when it is imported (``lazy``: also
    those its functions import)."""
    mods = modules()
    known = set(mods)
    graph = {}
    for name, path in mods.items():
        tree = ast.parse(path.read_text(), filename=str(path))
        nodes = all_import_nodes(tree) if lazy else import_time_nodes(tree.body)
        graph[name] = imported_modules(name, path, nodes, known)
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle as a path ``[a, b, ..., a]``, or None."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        path.append(m)
        for n in sorted(graph.get(m, ())):
            if state.get(n) == 1:
                return path[path.index(n):] + [n]
            if n not in state:
                found = visit(n)
                if found:
                    return found
        path.pop()
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state:
            found = visit(m)
            if found:
                return found
    return None


def test_the_import_graph_is_read():
    graph = import_graph()
    assert f"{PACKAGE}.cli" in graph and f"{PACKAGE}.sim.env" in graph
    assert f"{PACKAGE}.errors" in graph[f"{PACKAGE}.cli"]
    assert f"{PACKAGE}.sim.env" in graph[f"{PACKAGE}.sim"]  # sim/__init__ registers envs


def test_find_cycle_names_the_path():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]


def test_no_import_cycle_among_the_modules():
    """Module-level imports only; a function's own imports run later, when it is called
    (the CLI and the runner import torch and MuJoCo that way), so they are not edges."""
    cycle = find_cycle(import_graph())
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_nothing_imports_the_cli():
    """The library works without the CLI: no module imports cli.py, not even lazily, but
    ``__main__.py`` (``python -m plaid_cli``, the CLI's own entry point)."""
    cli = f"{PACKAGE}.cli"
    users = sorted(m for m, deps in import_graph(lazy=True).items() if cli in deps)
    assert users == [f"{PACKAGE}.__main__"]


#: the layers (docs/ARCHITECTURE.md): each part of the package and the other parts its
#: modules may import when they are imported (every part may import the package root,
#: for its version). What a part runs later, inside a function, is free: the runner and
#: the CLI reach the learners, the simulator and the policies that way.
#: the floor every part may stand on: errors, the bounds of user input (limits), where and
#: how files are written (fileio: atomic writes, locks; outputs: what may be written)
FLOOR = {"errors", "limits", "fileio", "outputs"}
LAYERS = {
    "errors": set(),
    "limits": set(),
    "fileio": {"errors"},
    "outputs": {"errors"},
    "curriculum": FLOOR,
    "sim": FLOOR,
    "policy": FLOOR | {"sim"},
    "learn": FLOOR | {"sim", "policy"},
    "evaluate": FLOOR | {"sim", "policy"},
    "sb3": FLOOR | {"sim"},
    "shipped": FLOOR,
    "runner": FLOOR | {"curriculum"},
    "stats": FLOOR,
    "report": FLOOR | {"stats"},
    "ui": FLOOR,
    "cli_args": FLOOR,
}
LAYERS["cli"] = set(LAYERS)  # the top: any part (most of them inside its commands)
LAYERS["__main__"] = {"cli"}  # python -m plaid_cli: the CLI's entry point, above it
#: third-party packages a part must not import when it is imported: the curriculum is
#: validated and planned without torch or MuJoCo, the simulator runs without torch
HEAVY = {"curriculum": {"torch", "mujoco"}, "sim": {"torch"}, "runner": {"torch", "mujoco"}}


def part(module: str) -> str:
    """``plaid_cli.sim.env`` -> ``sim``; the package root -> ``""``."""
    return module.split(".")[1] if "." in module else ""


def test_each_layer_imports_only_the_layers_below_it():
    bad = []
    graph = import_graph()
    unplaced = sorted({part(m) for m in graph} - set(LAYERS) - {""})
    assert not unplaced, f"parts with no layer in LAYERS (and docs/ARCHITECTURE.md): {unplaced}"
    for m, deps in graph.items():
        if part(m):
            allowed = LAYERS[part(m)] | {part(m), ""}
            bad += [f"{m} imports {d}" for d in sorted(deps) if part(d) not in allowed]
    assert not bad, "\n".join(bad)


def test_curriculum_and_sim_import_no_torch_when_imported():
    bad = []
    for m, path in modules().items():
        heavy = HEAVY.get(part(m), set())
        for node in import_time_nodes(ast.parse(path.read_text()).body):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if node.level == 0 else [])
            bad += [f"{m} imports {n}" for n in names if n.split(".")[0] in heavy]
    assert not bad, "\n".join(bad)


def long_functions() -> list[str]:
    """``file:line name (N lines)`` for each function or method over MAX_FUNCTION_LINES
    (from its ``def`` line to its last line) whose docstring gives no reason."""
    marker = re.compile(rf"(^|[.!?:]\s+){LONG_MARKER}\b")
    found = []
    for path in modules().values():
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            n = node.end_lineno - node.lineno + 1
            doc = ast.get_docstring(node) or ""
            if n > MAX_FUNCTION_LINES and not marker.search(doc):
                found.append(f"{path.relative_to(SRC.parent)}:{node.lineno} {node.name} "
                             f"({n} lines)")
    return found


def test_no_function_over_60_lines_unless_its_docstring_says_why():
    """A function over 60 lines is split, or its docstring has a sentence that starts
    "Long because" and says why it reads best in one piece."""
    found = long_functions()
    assert not found, (f"functions over {MAX_FUNCTION_LINES} lines without a "
                       f"'{LONG_MARKER} ...' sentence in their docstring:\n  "
                       + "\n  ".join(found))


def test_no_copied_block_of_6_lines_in_src():
    """``duplicates`` (a developer tool; skipped where it is not installed) finds no
    6-line run shared by two places in src/, the same or the same but for names."""
    tool = shutil.which("duplicates")
    if tool is None:
        pytest.skip("the duplicates command is not installed here")
    p = subprocess.run([tool, "--repo", str(SRC), "--min-lines", "6", "--most", "200"],
                       capture_output=True, text=True, timeout=120)
    lines = p.stdout.splitlines()
    incomplete = [ln for ln in lines if ln.startswith("incomplete:")]
    if incomplete:
        pytest.skip("duplicates did not read all of src/: " + "; ".join(incomplete))
    assert lines and lines[0].startswith("no duplicates"), p.stdout
