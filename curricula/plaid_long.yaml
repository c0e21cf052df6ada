# Candidate recipe (issue 24): curricula/plaid_reset_std.yaml with transfers and
# distillations trained on 3,072-action episodes (102 s; base/long_transfers.yaml) and
# gaps given twice the transfer budget. Both changes come from single-seed probes on the
# validation split:
# - the recipe's experts fall over 100 s because they never trained past 8.5 s: its steps
#   expert fell in 20 of 20 100-s episodes; fine-tuned for 600k samples on 1,024-action
#   episodes 12 of 20, on 256-action episodes (the control) still 20 of 20;
# - its gaps expert is under-trained: 600k more samples took it from 8 to 1 fall in 50.
# learn-flat and inject-terrain are the recipe's own steps, reused from earlier runs.
extends: base/long_transfers.yaml
name: plaid_long
description: >-
  PLAID with every transfer's std reset to 0.2, transfers and distillations on 102 s
  training episodes, and gaps learned with 1.2M samples; otherwise curricula/plaid_reset_std.yaml.
strategy: plaid
order: [flat, incline, steps, slopes, gaps]
overrides:
  learn-gaps: {budget: 1200000}
