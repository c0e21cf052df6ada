# MultiTasker (each stage learns every task so far, from the previous stage), with the settings of the candidate recipe curricula/plaid_long.yaml
# (base/long_transfers.yaml: exploration std reset at every transfer, 102 s episodes in
# transfers and distillations; the step that first learns gaps gets 1.2M samples), so
# that the comparison with PLAID changes one thing: the method.
extends: base/long_transfers.yaml
name: multitasker_long
description: >-
  MultiTasker (each stage learns every task so far, from the previous stage), with curricula/plaid_long.yaml's settings.
strategy: multitasker
order: [flat, incline, steps, slopes, gaps]
overrides:
  learn-flat+incline+steps+slopes+gaps: {budget: 1200000}
