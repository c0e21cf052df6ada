# TL-Only baseline (Figure 2c, appendix): a chain of transfers without distillation.
# Expanded into explicit steps by the compiler: `plaid plan curricula/tl_only.yaml` shows them.
version: 1
name: tl_only
description: >-
  Learn flat blind, inject terrain features, then transfer from task to task; the final policy is the last transfer (set strategy: tl_only_distill to end with a distillation of every task's result).
defaults:
  learner: ppo
  reward: paper
  budget: hour         # the tier of the shipped PLAID run (~1 h on 2 cores); --budget paper for the paper's scale
  seeds: [0]           # the paper reports 5 seeds: --seed 0 1 2 3 4
  eval: {episodes: 10, seconds: 20}
strategy: tl_only
order: [flat, incline, steps, slopes, gaps]   # the paper's task order (section 5, "Results")
