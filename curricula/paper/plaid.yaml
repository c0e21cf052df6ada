# PLAID: learn each new task by transfer, then distill every task so far into one policy,
# under the paper's protocol (protocol.yaml: PTD, no action prior, terrainrl reward,
# 100 s evaluation; its header lists the deviations that remain).
extends: protocol.yaml
name: paper_plaid
description: >-
  PLAID: learn each new task by transfer, then distill every task so far into one policy; the paper's protocol.
strategy: plaid
order: [flat, incline, steps, slopes, gaps]
