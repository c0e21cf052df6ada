"""The bounds of every number and name a user gives plaid, each given once.

A value outside its bound is refused before anything runs, by the model that reads it
(the curriculum schema, a learner's settings, a network's spec) or by the command-line
option that takes it, and all of them take the bound from here, so a quantity has one
bound wherever it is given (``defaults.eval.episodes``, an evaluate step's ``episodes``,
``--set episodes=`` and ``plaid eval --episodes`` agree). The bounds are generous: they
are there to refuse what cannot be meant (a 20 GB network, a budget of 1e29 samples, a
name that climbs out of the run store), not to tune anything.

This module imports nothing, so every part of the package may use it.
"""

from __future__ import annotations

NAME_LENGTH_MAX = 100
"""The longest curriculum name or task name."""

NAME_PATTERN = rf"^[A-Za-z0-9][A-Za-z0-9._-]{{0,{NAME_LENGTH_MAX - 1}}}$"
"""A curriculum's name: it names the directory ``<runs>/<name>/`` of its runs, so it is one
plain path component: a letter or digit, then letters, digits, ``.``, ``_`` or ``-`` (no
``/``, ``\\``, ``..``, no hidden or option-like name)."""

STEP_ID_LENGTH_MAX = 200
"""The longest step id: it names files (``<step>.metrics.jsonl``), which a file system
keeps under 255 bytes; a strategy's ids join task names (``distill-flat+incline``)."""

YAML_VALUES_MAX = 100_000

EXTENDS_DEPTH_MAX = 8
"""Most curriculum files in one ``extends:`` chain."""
"""Values a curriculum file may expand to, aliases and merges expanded: the shipped ones
have a few hundred; a few hundred bytes of nested aliases can make billions."""

SEED_MAX = 2**31 - 1
"""Seeds are 0 .. 2**31 - 1: numpy's and torch's generators take them all, and a run
directory ``<runs>/<name>/<seed>`` never starts with ``-``."""

SAMPLES_MAX = 10**10
"""The largest budget, in env samples (a step's, a preset's, ``--budget``, ``--samples``):
500 times the ``paper`` preset's learn budget; days of a GPU cluster's time."""

NUM_ENVS_MAX = 1024
"""Parallel simulations of one learner."""

HORIZON_MAX = 100_000

EPISODE_STEPS_MAX = 100_000
"""Most actions in one training episode (``episode_steps``; 30 actions a second: ~55 min)."""
"""Env steps per env per update (PPO) or per iteration (distillation)."""

ROLLOUT_SAMPLES_MAX = 2**20
"""``num_envs x horizon``: the samples of one rollout, held at once (about 0.5 GB of
observations), and the env steps PTD collects between updates."""

MINIBATCH_MAX = 65_536
"""Samples per gradient step (PPO's and distillation's ``minibatch``, PTD's
``batch_size``)."""

BUFFER_SAMPLES_MAX = 1_000_000
"""Samples a replay or aggregation buffer preallocates (about 1 GB for PTD's)."""

EPOCHS_MAX = 100
"""PPO's passes over each batch."""

UPDATES_MAX = 10_000_000
"""A count of gradient updates: distillation's per iteration and its annealing, PTD's
between target copies."""

LEARNING_RATE_MAX = 1.0
"""A learning rate (Adam's or SGD's): past 1 an update overshoots anything it learns."""

THREADS_MAX = 64
"""Torch threads of a learner's updates."""

HIDDEN_WIDTH_MAX = 4096
"""Units of a network's hidden or terrain layer (the paper's widest is 512; two layers of
4096 are about 17 million weights per network)."""

STD_MAX = 2.0
"""An exploration std in normalised action units (``init_std``, ``reset_std``): 2 spans
the whole action range; the paper's is 0.2."""

EVAL_EPISODES_MAX = 256
"""Evaluation episodes per policy and task."""

EVAL_SECONDS_MIN = 0.1
"""The shortest evaluation episode, in simulated seconds (a few control steps)."""

EVAL_SECONDS_MAX = 100
"""The longest evaluation episode, in simulated seconds (the paper's evaluation: at most
100 s per episode)."""
