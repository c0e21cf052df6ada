# Parallel baseline (Figure 2b): learn every task from scratch, then distill them into one policy.
# Expanded into explicit steps by the compiler: `plaid plan curricula/parallel.yaml` shows them.
version: 1
name: parallel
description: >-
  Learn each task independently from scratch with terrain features, then one distillation of all the policies.
defaults:
  learner: ppo
  reward: paper
  budget: paper        # 20M samples from scratch, 5M per transfer, 2M per distillation
  seeds: [0, 1, 2, 3, 4]   # the paper reports 5 seeds, mean +- std
  eval: {episodes: 10, seconds: 20}
strategy: parallel
order: [flat, incline, steps, slopes, gaps]   # the paper's task order (section 6)
