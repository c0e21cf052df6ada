# The paper's protocol (Berseth et al. 2018, section 5 and appendix), shared by the five
# method files beside it (`extends: protocol.yaml`): one place defines it.
#   learner   PTD (CACLA-style positive-TD actor-critic), exploration with a constant
#             Gaussian std: noise_std 0.2 normalised units = 0.1 x the joint range (the
#             paper's; the original code used 0.15 x range), ε 0.2 -> 0.1
#   network   outputs the PD targets directly (action_prior: none; plaid's default adds the
#             reference pose to the mean, which the paper does not)
#   reward    the original code's terms (`terrainrl`)
#   eval      up to 100 s per episode, as the paper's evaluation (validation split)
# Deviations that remain, chosen for two CPU cores:
#   budget    `hour` (600k samples from scratch, 600k per transfer, 250k per distillation);
#             the paper trained for millions (`--budget paper` gives its scale)
#   seeds     0 and 1 (the paper: 5); `--seed 0 1 2 3 4` for the paper's count
#   PTD       plaid's batching (minibatches of 256 per 16 new samples, target copied every
#             50 updates, actor lr 3e-4; src/plaid_cli/learn/ptd.py says why)
version: 1
defaults:
  learner: ptd
  reward: terrainrl
  network: {action_prior: none}
  settings: {noise_std: 0.2}
  budget: hour
  seeds: [0, 1]
  eval: {episodes: 10, seconds: 100}
