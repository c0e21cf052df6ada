"""The curriculum DSL: load a YAML curriculum, compile it into steps, plan what to run.

    cur = load_curriculum("curricula/plaid.yaml")          # ConfigError with file:line:col
    steps = compile_curriculum(cur, seed=0, validate_params=terrain.make_params)
    for p in plan(steps, store):                            # fingerprints vs the store
        print(p.step.id, p.status, p.reason)

No torch or mujoco here (DESIGN.md, one-way imports): terrain parameters and learner
settings are checked through hooks the caller passes, or by the runner.
"""

from .compile import CompiledStep, compile_curriculum, expand_strategy, is_path_ref, step_graph
from .graph import DAG, CycleError
from .load import SourceMap, load_curriculum, loads
from .plan import (
    FORMAT_VERSION,
    Fingerprint,
    MemoryStore,
    PlannedStep,
    Store,
    dot,
    fingerprint,
    fingerprint_parts,
    mermaid,
    plan,
)
from .schema import BUILTIN_BUDGETS, STRATEGIES, TERRAIN_KINDS, Curriculum, Step

__all__ = [
    "BUILTIN_BUDGETS", "CompiledStep", "Curriculum", "CycleError", "DAG", "FORMAT_VERSION",
    "Fingerprint", "MemoryStore", "PlannedStep", "STRATEGIES", "SourceMap", "Step", "Store",
    "TERRAIN_KINDS", "compile_curriculum", "dot", "expand_strategy", "fingerprint",
    "fingerprint_parts", "is_path_ref", "load_curriculum", "loads", "mermaid", "plan",
    "step_graph",
]
