# Shared settings of the *_long curricula (curricula/plaid_long.yaml and its baselines):
# the std-reset recipe (every transfer starts exploring at a fresh network's std, 0.2)
# with transfers and distillations trained on 3,072-action episodes (102 s), evaluated
# as the paper evaluates (up to 100 s per episode). Learn steps from scratch keep
# 256-action episodes. Not a curriculum by itself: a file that says
# `extends: base/long_transfers.yaml` adds its strategy and order (and may change any
# key; mappings merge key by key).
version: 1
defaults:
  learner: ppo
  reward: paper
  budget: hour          # 600k from scratch, 600k per transfer, 250k per distillation
  reset_std: 0.2        # every transfer (a learn step `from` a policy)
  transfer_settings: {episode_steps: 3072}
  distill_settings: {episode_steps: 3072}
  seeds: [0]
  eval: {episodes: 10, seconds: 100}   # validation split
