"""What several test files share: the ``plaid`` fixture, the command line run as a user
runs it (a fresh interpreter, its exit code and its output)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest


class PlaidCLI:
    """``plaid(*args)`` runs ``plaid ARGS`` to the end; ``plaid.start(*args)`` in the
    background. Arguments may be paths or numbers (they are passed as ``str``)."""

    def command(self, args, pre: str | None = None) -> list[str]:
        """The interpreter's command line. ``pre``: Python run before the CLI starts (to
        hide a package, say ``sys.modules['ray'] = None``)."""
        if pre is None:
            return [sys.executable, "-m", "plaid_cli.cli", *map(str, args)]
        code = (f"import sys; {pre}\nfrom plaid_cli.cli import main; "
                "sys.argv = ['plaid'] + sys.argv[1:]; main()")
        return [sys.executable, "-c", code, *map(str, args)]

    @staticmethod
    def env(extra: dict[str, str] | None = None) -> dict[str, str]:
        # OpenMP threads that wait passively: the tests share the CPUs with each other
        return {**os.environ, "OMP_WAIT_POLICY": "PASSIVE", **(extra or {})}

    def __call__(self, *args, cwd: Path | str | None = None, check: bool = True,
                 timeout: float = 600, env: dict[str, str] | None = None,
                 pre: str | None = None) -> subprocess.CompletedProcess:
        """Run to the end. ``check``: exit code 0. Never a traceback, whatever the code."""
        p = subprocess.run(self.command(args, pre), cwd=cwd, capture_output=True, text=True,
                           timeout=timeout, env=self.env(env))
        if check:
            assert p.returncode == 0, p.stderr + p.stdout
        assert "Traceback" not in p.stderr, p.stderr
        return p

    def start(self, *args, cwd: Path | str | None = None, output: bool = True,
              env: dict[str, str] | None = None) -> subprocess.Popen:
        """Start in the background, SIGINT at its default (a shell that started pytest in
        the background may have set it to "ignore"). ``output``: pipe stdout and stderr
        (text); otherwise discard them."""
        stream = subprocess.PIPE if output else subprocess.DEVNULL
        return subprocess.Popen(
            self.command(args), cwd=cwd, env=self.env(env), stdout=stream, stderr=stream,
            text=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


@pytest.fixture(scope="session")
def plaid() -> PlaidCLI:
    """The ``plaid`` command line (see PlaidCLI)."""
    return PlaidCLI()
