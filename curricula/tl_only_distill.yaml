# TL-Only + distillation baseline (appendix): the TL-Only chain of transfers, then one distillation of every task's result.
# Expanded into explicit steps by the compiler: `plaid plan curricula/tl_only_distill.yaml` shows them.
version: 1
name: tl_only_distill
description: >-
  Learn flat blind, inject terrain features, then transfer from task to task; then distill every task's transfer result into one policy (the steps before the distillation are those of tl_only, and a run reuses them).
defaults:
  learner: ppo
  reward: paper
  budget: hour         # the tier of the shipped PLAID run (~1 h on 2 cores); --budget paper for the paper's scale
  seeds: [0]           # the paper reports 5 seeds: --seed 0 1 2 3 4
  eval: {episodes: 10, seconds: 20}
strategy: tl_only_distill
order: [flat, incline, steps, slopes, gaps]   # the paper's task order (section 5, "Results")
