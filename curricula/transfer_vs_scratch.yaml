# Transfer vs. scratch (issue 9): on incline and on steps, does starting from the current
# policy beat a fresh sighted network given the same budget? Under both action priors, and
# with the transferred policy's exploration std reset to the scratch value (0.2).
# Hours on two cores: check it with `plaid validate` / `plaid plan`, run it with
# `plaid run curricula/transfer_vs_scratch.yaml` (all three seeds by default).
version: 1
name: transfer_vs_scratch
description: >-
  Transfer vs. scratch on incline and steps at the same (hour transfer) budget, 3 seeds.
  Action prior `reference` (the network's default): transfer from the shipped PLAID run's
  sighted flat walker (incline) and its flat+incline distillation (steps), as they are and
  with the std reset to 0.2, against a fresh sighted network. Action prior `none` (the
  paper's form): a flat walker learned from scratch with action_prior none, terrain
  injected, then the same comparison on incline and steps from it.
defaults:
  learner: ppo
  reward: paper
  budget: hour         # 600k per transfer; every scratch step here takes the same 600k
  seeds: [0, 1, 2]
  eval: {episodes: 10, seconds: 20}
steps:
  # --- action_prior: reference (the default); sources from the shipped run (seed 0) ---
  - id: ref-transfer-incline
    description: incline, transfer from the shipped sighted flat walker
    learn: {task: incline, from: models/plaid/0/inject-terrain.pt}
  - id: ref-transfer-incline-std
    description: incline, the same transfer with the std reset to the scratch value
    learn: {task: incline, from: models/plaid/0/inject-terrain.pt, reset_std: 0.2}
  - id: ref-scratch-incline
    description: incline, a fresh sighted network at the transfer budget
    learn: {task: incline, features: [character, terrain], budget: transfer}
  - id: ref-transfer-steps
    description: steps, transfer from the shipped flat+incline policy
    learn: {task: steps, from: models/plaid/0/distill-flat+incline.pt}
  - id: ref-transfer-steps-std
    description: steps, the same transfer with the std reset to the scratch value
    learn: {task: steps, from: models/plaid/0/distill-flat+incline.pt, reset_std: 0.2}
  - id: ref-scratch-steps
    description: steps, a fresh sighted network at the transfer budget
    learn: {task: steps, features: [character, terrain], budget: transfer}

  # --- action_prior: none (the paper's form): its own flat walker first ---
  - id: none-learn-flat
    description: flat, blind, from scratch, the network outputs the action itself
    learn: {task: flat, budget: learn, network: {action_prior: none}}
  - id: none-inject-terrain
    description: add the terrain inputs (the function is unchanged)
    inject: {from: none-learn-flat, features: [terrain], init: zero}
  - id: none-transfer-incline
    learn: {task: incline, from: none-inject-terrain}
  - id: none-transfer-incline-std
    learn: {task: incline, from: none-inject-terrain, reset_std: 0.2}
  - id: none-scratch-incline
    learn: {task: incline, features: [character, terrain], budget: transfer,
            network: {action_prior: none}}
  - id: none-transfer-steps
    description: steps, transfer from the sighted flat walker (this branch has no distillation)
    learn: {task: steps, from: none-inject-terrain}
  - id: none-transfer-steps-std
    learn: {task: steps, from: none-inject-terrain, reset_std: 0.2}
  - id: none-scratch-steps
    learn: {task: steps, features: [character, terrain], budget: transfer,
            network: {action_prior: none}}

  - id: eval
    description: every result on the task it learned (and the other one)
    evaluate:
      policies: [ref-transfer-incline, ref-transfer-incline-std, ref-scratch-incline,
                 ref-transfer-steps, ref-transfer-steps-std, ref-scratch-steps,
                 none-transfer-incline, none-transfer-incline-std, none-scratch-incline,
                 none-transfer-steps, none-transfer-steps-std, none-scratch-steps]
      tasks: [incline, steps]
