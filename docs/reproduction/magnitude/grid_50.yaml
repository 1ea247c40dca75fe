fingerprint: 046360d13bf2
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
  - tc
  - rc
  - fastmix
  fusions:
  - gmf
  steps: 100
  fault_every: 20
  preset: paper
  scenario_file: ''
  edge_budget: 1
  base_seed: 0
  burn_in: null
  centralised: true
  undegraded: true
  degradation_magnitude: 50.0
