# TL-Only baseline (Figure 2c, appendix): a chain of transfers without distillation.
# Expanded into explicit steps by the compiler: `plaid plan curricula/tl_only.yaml` shows them.
version: 1
name: tl_only
description: >-
  Learn flat blind, inject terrain features, then transfer from task to task; the final policy is the last transfer (set strategy: tl_only_distill to end with a distillation of every task's result).
defaults:
  learner: ppo
  reward: paper
  budget: paper        # 20M samples from scratch, 5M per transfer, 2M per distillation
  seeds: [0, 1, 2, 3, 4]   # the paper reports 5 seeds, mean +- std
  eval: {episodes: 10, seconds: 20}
strategy: tl_only
order: [flat, incline, steps, slopes, gaps]   # the paper's task order (section 6)
