# PLAID (Berseth et al. 2018, Figure 2d): transfer to each new task, then distill it into one policy.
# Expanded into explicit steps by the compiler: `plaid plan curricula/plaid.yaml` shows them.
version: 1
name: plaid
description: >-
  Learn flat blind, inject terrain features, then for each new task learn it by transfer from the latest integrated policy and distill all tasks so far into one student (experts: the previous integrated policy for the old tasks, the new policy for the new task).
defaults:
  learner: ppo
  reward: paper
  budget: paper        # 20M samples from scratch, 5M per transfer, 2M per distillation
  seeds: [0, 1, 2, 3, 4]   # the paper reports 5 seeds, mean +- std
  eval: {episodes: 10, seconds: 20}
strategy: plaid
order: [flat, incline, steps, slopes, gaps]   # the paper's task order (section 6)
