"""Strategies: a task order expanded into explicit steps.

The strategies are the four curricula of the paper's Figure 2 (Berseth et al. 2018,
section 4, "Progressive Learning") for a task order ``t0, t1, ..., tn``:

- ``plaid``: learn t0 blind from scratch (or take ``start``), inject terrain; then for each
  new task ti: learn ti from the latest integrated policy (transfer), and distill all tasks
  so far into a student initialised from the new expert, the experts being the previous
  integrated policy for t0..t(i-1) and the new policy for ti (appendix, "Distillation":
  "initialize the policy from the most recently trained policy"; "the expert used to
  generate actions for tasks 0-i is pi_i ... for task i+1 is pi_i+1").
- ``multitasker``: learn t0 blind, inject terrain, then learn t0..ti jointly for each i, each
  from the previous multi-task policy (section 5.1, "Transfer Learning": "initialized from
  the final MultiTasker model of the preceding task").
- ``parallel``: learn every task from scratch with terrain features, then one distillation.
- ``tl_only``: learn t0 blind, inject terrain, then a chain of transfers t1, t2, ...;
  ``tl_only_distill`` adds a final distillation of every task's transfer result
  (appendix, "TL-Only baseline").

Every strategy ends with an ``eval`` step: its final policy on every task of the order.
Each expanded step remembers the line of the file that made it (a :class:`~.source.Site`),
so an error in it points there.
"""

from __future__ import annotations

from collections.abc import Callable

from ..limits import STEP_ID_LENGTH_MAX
from .fields import FEATURE_GROUPS
from .schema import Curriculum
from .source import Locator, Site
from .specs import Step


def _plus(names: list[str]) -> str:
    return "+".join(names)


class _Expansion:
    """The steps of one strategy as YAML would spell them, each with where it came from."""

    def __init__(self, cur: Curriculum):
        self.start = cur.start
        self.order = list(cur.order or [])
        self.raw: list[tuple[dict, tuple]] = []

    def add(self, step: dict, loc: tuple) -> str:
        self.raw.append((step, loc))
        return step["id"]

    def first_policy(self) -> str:
        """Blind t0 from scratch (or `start`), then terrain injected: the sighted π_1."""
        order, src = self.order, self.start
        if src is None:
            src = self.add({"id": f"learn-{order[0]}", "learn": {"task": order[0]},
                            "description": f"learn {order[0]} blind, from scratch"},
                           ("order", 0))
        return self.add({"id": "inject-terrain",
                         "inject": {"from": src, "features": ["terrain"]},
                         "description": "add terrain features to the walker (function "
                         "unchanged)"}, ("strategy",))


def _plaid(x: _Expansion) -> str:
    order = x.order
    prev = x.first_policy()
    for i in range(1, len(order)):
        t = order[i]
        new = x.add({"id": f"learn-{t}", "learn": {"task": t, "from": prev},
                     "description": f"transfer: learn {t} from {prev}"}, ("order", i))
        experts = {old: prev for old in order[:i]}
        experts[t] = new
        prev = x.add({"id": f"distill-{_plus(order[: i + 1])}",
                      "distill": {"experts": experts, "init": new},
                      "description": f"integrate {t} with {_plus(order[:i])}"}, ("order", i))
    return prev


def _multitasker(x: _Expansion) -> str:
    order = x.order
    prev = x.first_policy()
    for i in range(1, len(order)):
        prev = x.add({"id": f"learn-{_plus(order[: i + 1])}",
                      "learn": {"tasks": order[: i + 1], "from": prev},
                      "description": f"learn {', '.join(order[: i + 1])} together"},
                     ("order", i))
    return prev


def _parallel(x: _Expansion) -> str:
    order = x.order
    learned = {}
    for i, t in enumerate(order):
        learned[t] = x.add({"id": f"learn-{t}",
                            "learn": {"task": t, "features": list(FEATURE_GROUPS)},
                            "description": f"learn {t} from scratch, sighted"}, ("order", i))
    if len(order) == 1:
        return learned[order[0]]
    # the student starts from the first task's policy: the paper found only flat learnt
    # well from scratch (section 4)
    return x.add({"id": f"distill-{_plus(order)}",
                  "distill": {"experts": learned, "init": learned[order[0]]},
                  "description": "combine the independently learned policies"},
                 ("strategy",))


def _tl_only(x: _Expansion, distill: bool = False) -> str:
    order = x.order
    prev = x.first_policy()
    experts = {order[0]: prev}
    for i in range(1, len(order)):
        t = order[i]
        prev = x.add({"id": f"learn-{t}", "learn": {"task": t, "from": prev},
                      "description": f"transfer: learn {t} from {experts[order[i - 1]]}"},
                     ("order", i))
        experts[t] = prev
    if not distill or len(order) == 1:
        return prev
    return x.add({"id": f"distill-{_plus(order)}",
                  "distill": {"experts": experts, "init": prev},
                  "description": "combine every task's transfer result"}, ("strategy",))


EXPANSIONS: dict[str, Callable[[_Expansion], str]] = {
    "plaid": _plaid,
    "multitasker": _multitasker,
    "parallel": _parallel,
    "tl_only": _tl_only,
    "tl_only_distill": lambda x: _tl_only(x, distill=True),
}
"""Each strategy (:data:`~.fields.STRATEGIES`): adds its steps, returns its final policy."""


def expand_strategy(cur: Curriculum) -> list[tuple[Step, Site]]:
    """The explicit steps of ``cur.strategy`` over ``cur.order`` (see the module docstring)."""
    x = _Expansion(cur)
    final = EXPANSIONS[cur.strategy](x)
    x.add({"id": "eval", "evaluate": {"policies": [final], "tasks": x.order},
           "description": "the final policy on every task"}, ("strategy",))
    for step, loc in x.raw:
        if len(step["id"]) > STEP_ID_LENGTH_MAX:
            # ids join task names: each name is short enough, a long order's join may not be
            raise Locator.of(cur).field(loc, f"this order makes the step id {step['id'][:40]!r}"
                                        f"... of {len(step['id'])} characters; a step id is "
                                        f"at most {STEP_ID_LENGTH_MAX} (it names files): "
                                        "give the tasks shorter names")
    return [(Step.model_validate(step), Site(step["id"], loc, explicit=False))
            for step, loc in x.raw]
