# TL-Only (a chain of transfers, no distillation), with the settings of the candidate recipe curricula/plaid_long.yaml
# (base/long_transfers.yaml: exploration std reset at every transfer, 102 s episodes in
# transfers and distillations; the step that first learns gaps gets 1.2M samples), so
# that the comparison with PLAID changes one thing: the method.
extends: base/long_transfers.yaml
name: tl_only_long
description: >-
  TL-Only (a chain of transfers, no distillation), with curricula/plaid_long.yaml's settings.
strategy: tl_only
order: [flat, incline, steps, slopes, gaps]
overrides:
  learn-gaps: {budget: 1200000}
