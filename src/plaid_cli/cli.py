"""The ``plaid`` command line. Each command parses, calls one library function and maps
errors to exit codes; nothing imports this module (DESIGN.md)."""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Annotated, Optional

import typer
from rich.console import Console
from rich.table import Table

from . import __version__
from .errors import PlaidError

app = typer.Typer(
    name="plaid",
    help="Progressive multi-skill RL of locomotion (PLAID) for a MuJoCo planar biped.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
env_app = typer.Typer(help="The simulated tasks and their Gymnasium envs.", no_args_is_help=True)
app.add_typer(env_app, name="env")

out = Console()
err = Console(stderr=True)


def _version(value: bool) -> None:
    if value:
        out.print(f"plaid {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        Optional[bool],
        typer.Option("--version", callback=_version, is_eager=True, help="Print the version."),
    ] = None,
) -> None:
    """plaid: learn terrain skills by transfer, integrate them by distillation."""


@env_app.command("list")
def env_list(
    json_out: Annotated[bool, typer.Option("--json", help="Print JSON instead of a table.")] = False,
) -> None:
    """List the tasks: Gymnasium ids, spaces and terrain parameters."""
    import json

    from .sim import biped, observations as obs_mod, terrain
    from .sim.tasks import BUILTIN_TASKS

    rows = []
    for name, spec in BUILTIN_TASKS.items():
        rows.append(
            {
                "task": name,
                "id": spec.env_id,
                "observation": {g: obs_mod.GROUP_SIZE[g] for g in obs_mod.GROUP_ORDER},
                "action": {"shape": [len(biped.JOINTS)], "joints": list(biped.JOINTS)},
                "terrain": terrain.describe(spec.terrain),
                "params": spec.terrain_params().model_dump(),
            }
        )
    if json_out:
        out.print_json(json.dumps(rows))
        return
    first = rows[0]
    table = Table(
        title="plaid tasks",
        caption=(
            f"every task: observation = character {first['observation']['character']} + "
            f"terrain {first['observation']['terrain']} floats; action = "
            f"{first['action']['shape'][0]} PD target angles (rad)"
        ),
        show_lines=True,
    )
    table.add_column("task", no_wrap=True)
    table.add_column("Gymnasium id", no_wrap=True)
    table.add_column("terrain and parameter defaults")
    for r in rows:
        params = ", ".join(f"{k}={v}" for k, v in r["params"].items()) or "-"
        table.add_row(r["task"], r["id"], f"{r['terrain']}\n[dim]{params}[/]")
    out.print(table)


@app.command()
def render(
    policy: Annotated[
        Optional[str], typer.Argument(help="A policy file; omitted: the reference motion.")
    ] = None,
    task: Annotated[str, typer.Option("--task", "-t", help="Task (terrain) to render on.")] = "flat",
    output: Annotated[Path, typer.Option("--output", "-o", help="Output .gif (or .mp4).")] = Path(
        "out.gif"
    ),
    seconds: Annotated[float, typer.Option(help="Seconds of simulated time.", min=0.1, max=100)] = 4.0,
    seed: Annotated[int, typer.Option(help="Terrain seed.")] = 0,
) -> None:
    """Render the reference motion (or a policy) walking on a generated terrain."""
    if policy is not None:
        raise PlaidError(
            f"rendering a policy ({policy}) needs the policy module, which this version of "
            "plaid does not have yet; omit the policy to render the reference motion"
        )
    from .sim.playback import render_reference

    path = render_reference(output, task=task, seconds=seconds, seed=seed)
    out.print(f"wrote {path}")


def main() -> None:
    """Entry point: user errors become one paragraph and a non-zero exit, never a traceback.

    Usage errors, --help and Ctrl-C are handled by typer (standalone mode); PlaidError is
    plaid's own user-facing error; anything else is a bug and says so.
    """
    try:
        app()
    except PlaidError as exc:
        err.print(f"[bold red]error:[/] {exc}", highlight=False, soft_wrap=True)
        sys.exit(exc.exit_code)
    except Exception as exc:
        if os.environ.get("PLAID_DEBUG"):
            raise
        err.print(
            f"[bold red]internal error:[/] {type(exc).__name__}: {exc}. This is a bug in plaid; "
            "rerun with PLAID_DEBUG=1 for the traceback.",
            highlight=False,
        )
        sys.exit(70)


if __name__ == "__main__":
    main()
