fingerprint: 2b6ddd23b64b
grid:
  sizes:
  - 5
  - 15
  - 30
  sequences: 10
  strategies:
  - none
  - random
  - greedy
  - rc
  - tc
  - fastmix
  - tc_mh
  - tc_weights
  - tc_drop
  - tc_nu1e-2
  - tc_nuhalf
  - tc_literal
  - tc_relaxed
  - rc_mh
  - rc_weights
  - rc_drop
  - rc_nu1e-2
  - rc_nuhalf
  - rc_literal
  - rc_relaxed
  - tc_paper
  fusions:
  - gmf
  - amf
  steps: 100
  fault_every: 20
  preset: paper
  scenario_file: ''
  edge_budget: 1
  base_seed: 0
  burn_in: null
  centralised: true
  undegraded: true
  degradation_magnitude: null
