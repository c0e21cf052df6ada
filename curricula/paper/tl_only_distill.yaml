# TL-Only + distill: the chain of transfers, then one distillation of every task's result,
# under the paper's protocol (protocol.yaml: PTD, no action prior, terrainrl reward,
# 100 s evaluation; its header lists the deviations that remain).
extends: protocol.yaml
name: paper_tl_only_distill
description: >-
  TL-Only + distill: the chain of transfers, then one distillation of every task's result; the paper's protocol.
strategy: tl_only_distill
order: [flat, incline, steps, slopes, gaps]
