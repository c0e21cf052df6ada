# PLAID (Berseth et al. 2018, Figure 2d): transfer to each new task, then distill it into one policy.
# Expanded into explicit steps by the compiler: `plaid plan curricula/plaid.yaml` shows them.
version: 1
name: plaid
description: >-
  Learn flat blind, inject terrain features, then for each new task learn it by transfer from the latest integrated policy and distill all tasks so far into one student (experts: the previous integrated policy for the old tasks, the new policy for the new task).
defaults:
  learner: ppo
  reward: paper
  budget: hour         # ~1 h on 2 cores: 600k from scratch, 600k per transfer, 250k per distillation
  seeds: [0]           # the paper reports 5 seeds: --seed 0 1 2 3 4 (and --budget paper for its scale)
  eval: {episodes: 10, seconds: 20}
strategy: plaid
order: [flat, incline, steps, slopes, gaps]   # the paper's task order (section 5, "Results")
