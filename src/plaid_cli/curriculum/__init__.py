"""The curriculum DSL: load a YAML curriculum, compile it into steps, plan what to run.

    cur = load_curriculum("curricula/plaid.yaml")          # ConfigError with file:line:col
    steps = compile_curriculum(cur, seed=0, validate_params=terrain.make_params)
    for p in plan(steps, store):                            # fingerprints vs the store
        print(p.step.id, p.status, p.reason)

Modules, each importing only those before it: :mod:`.source` (positions, located errors),
:mod:`.fields` (the literal lists, once), :mod:`.specs` (the four kinds of step, each with
its own references and compilation), :mod:`.schema` (the whole file), :mod:`.load` (YAML
with positions), :mod:`.strategies` (a task order -> steps), :mod:`.overrides`
(``--set``/``--budget``), :mod:`.graph` (a DAG), :mod:`.compile` and :mod:`.plan`
(fingerprints, reasons, diagrams).

No torch or mujoco here (the packages import one way: the runner imports the curriculum,
the simulator and the learners; the curriculum imports neither): terrain parameters and
learner settings are checked through hooks the caller passes, or by the runner.
"""

from .compile import CompiledStep, compile_curriculum, expand_strategy, is_path_ref
from .graph import DAG, CycleError
from .load import load_curriculum, loads
from .plan import (
    FINGERPRINT_VERSION,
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
from .source import SourceMap
from .specs import SPECS, StepSpec

__all__ = [
    "BUILTIN_BUDGETS", "CompiledStep", "Curriculum", "CycleError", "DAG",
    "FINGERPRINT_VERSION", "Fingerprint", "MemoryStore", "PlannedStep", "SPECS", "STRATEGIES",
    "SourceMap", "Step", "StepSpec", "Store", "TERRAIN_KINDS", "compile_curriculum", "dot",
    "expand_strategy", "fingerprint", "fingerprint_parts", "is_path_ref", "load_curriculum",
    "loads", "mermaid", "plan",
]
