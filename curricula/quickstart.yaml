# A complete, small PLAID run from the shipped flat walker (minutes on two cores):
# add terrain features, learn incline by transfer, integrate both skills by distillation,
# and evaluate the result on both tasks. Paths are relative to where `plaid run` is run.
version: 1
name: quickstart
description: >-
  PLAID on two tasks starting from models/flat.pt: inject terrain, transfer to incline,
  distill flat + incline, evaluate.
defaults:
  learner: ppo
  reward: paper
  seeds: [0]
  eval: {episodes: 5, seconds: 10}
steps:
  - id: flat-sighted
    description: the shipped flat walker, now also reading the terrain (function unchanged)
    inject: {from: models/flat.pt, features: [terrain], init: zero}
  - id: incline
    description: transfer learning from the sighted flat walker
    learn: {task: incline, from: flat-sighted, budget: 400000}
  - id: flat+incline
    description: one policy for both terrains; the student starts from the incline expert
    distill:
      experts: {flat: models/flat.pt, incline: incline}
      init: incline
      budget: 150000
  - id: eval
    evaluate: {policies: [flat+incline], tasks: [flat, incline]}
