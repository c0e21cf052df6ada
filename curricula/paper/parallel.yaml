# Parallel: every task from scratch (sighted), then one distillation,
# under the paper's protocol (protocol.yaml: PTD, no action prior, terrainrl reward,
# 100 s evaluation; its header lists the deviations that remain).
extends: protocol.yaml
name: paper_parallel
description: >-
  Parallel: every task from scratch (sighted), then one distillation; the paper's protocol.
strategy: parallel
order: [flat, incline, steps, slopes, gaps]
