# Parallel baseline (Figure 2b): learn every task from scratch, then distill them into one policy.
# Expanded into explicit steps by the compiler: `plaid plan curricula/parallel.yaml` shows them.
version: 1
name: parallel
description: >-
  Learn each task independently from scratch with terrain features, then one distillation of all the policies.
defaults:
  learner: ppo
  reward: paper
  budget: hour         # the tier of the shipped PLAID run (~1 h on 2 cores); --budget paper for the paper's scale
  seeds: [0]           # the paper reports 5 seeds: --seed 0 1 2 3 4
  eval: {episodes: 10, seconds: 20}
strategy: parallel
order: [flat, incline, steps, slopes, gaps]   # the paper's task order (section 5, "Results")
