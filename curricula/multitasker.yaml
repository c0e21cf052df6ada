# MultiTasker baseline (Figure 2a): add one task at a time and train on all tasks so far together.
# Expanded into explicit steps by the compiler: `plaid plan curricula/multitasker.yaml` shows them.
version: 1
name: multitasker
description: >-
  Learn flat blind, inject terrain features, then learn flat..t_i jointly for each new task, each from the previous multi-task policy (section 5.1, "Transfer Learning").
defaults:
  learner: ppo
  reward: paper
  budget: hour         # the tier of the shipped PLAID run (~1 h on 2 cores); --budget paper for the paper's scale
  seeds: [0]           # the paper reports 5 seeds: --seed 0 1 2 3 4
  eval: {episodes: 10, seconds: 20}
strategy: multitasker
order: [flat, incline, steps, slopes, gaps]   # the paper's task order (section 5, "Results")
