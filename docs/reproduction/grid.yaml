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
