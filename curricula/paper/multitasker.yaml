# MultiTasker: each stage learns every task so far together, from the previous stage,
# under the paper's protocol (protocol.yaml: PTD, no action prior, terrainrl reward,
# 100 s evaluation; its header lists the deviations that remain).
extends: protocol.yaml
name: paper_multitasker
description: >-
  MultiTasker: each stage learns every task so far together, from the previous stage; the paper's protocol.
strategy: multitasker
order: [flat, incline, steps, slopes, gaps]
