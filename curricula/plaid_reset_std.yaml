# PLAID as curricula/plaid.yaml, but every transfer starts exploring at a fresh network's
# std (0.2, normalised units). The paper's learner explores with a constant std (0.1 x the
# action range); PPO learns its std, and over plaid.yaml's chain it decays (0.13 after flat,
# 0.10 after slopes), so each new terrain is explored less than a scratch learner explores it.
# The first steps (learn-flat, inject-terrain) are plaid.yaml's own and are reused from its runs.
version: 1
name: plaid_reset_std
description: >-
  PLAID (transfer, then distill) with every transfer's exploration std reset to 0.2, a fresh network's; otherwise curricula/plaid.yaml.
defaults:
  learner: ppo
  reward: paper
  budget: hour         # as plaid.yaml: 600k from scratch, 600k per transfer, 250k per distillation
  reset_std: 0.2       # every learn step `from` a policy; learn-flat (from scratch) unchanged
  seeds: [0]
  eval: {episodes: 10, seconds: 20}
strategy: plaid
order: [flat, incline, steps, slopes, gaps]
