"""The errors plaid reports to users.

Every error a user can cause (bad input, a bad file, a bad setting) is a ``PlaidError``;
the CLI prints its message as one paragraph and exits with ``exit_code``. Anything else
escaping to the CLI is a bug and is reported as one.
"""

from __future__ import annotations


class PlaidError(Exception):
    """A user-facing error: the message says what is wrong and where."""

    exit_code = 2


class ConfigError(PlaidError):
    """A setting, parameter or curriculum field is invalid."""


class SimulationError(PlaidError):
    """The simulator was driven with input it cannot use (an action of the wrong shape, NaN)."""


class ArtifactError(PlaidError):
    """A policy or checkpoint file is missing, corrupt, tampered, foreign or too new."""


class EnvironmentFault(PlaidError):
    """The machine refused an operation plaid needed: a read-only or full disk, a denied
    permission, an unreadable file. Not a bug and not bad input: the message names the
    path and what to do, and nothing partial was left behind."""

    exit_code = 4
