# TL-Only: a chain of transfers, no integration,
# under the paper's protocol (protocol.yaml: PTD, no action prior, terrainrl reward,
# 100 s evaluation; its header lists the deviations that remain).
extends: protocol.yaml
name: paper_tl_only
description: >-
  TL-Only: a chain of transfers, no integration; the paper's protocol.
strategy: tl_only
order: [flat, incline, steps, slopes, gaps]
