# Lighter scenario for quick runs: the paper's geometry and sensor, fewer births (0.25 per
# step) and a shorter run. See paper.yaml for the paper's values.
world:
  box_min: [-50.0, -50.0]
  box_max: [50.0, 50.0]
  dt: 1.0
  steps: 60
targets:
  birth_rate: 0.25
  birth_spread: 10.0
  speed: 2.0
  process_noise: 0.001
  p_survival: 0.98
sensor:
  p_detect: 0.95
  R: [[1.0, 0.0], [0.0, 1.0]]
  clutter_rate: 1.0
  fov_radius: 20.0
robots:
  box_min: [-50.0, -50.0, 0.0]
  box_max: [50.0, 100.0, 100.0]
  max_speed: 5.0
  initial_spacing: 20.0
  altitude: 20.0
degradation:
  mode: every
  every: 25
  events: []
  magnitude: 5.0
filter:
  dt: 1.0
  process_noise: 0.01   # tuning: above the truth's 0.001
  p_survival: 0.98
  p_detect: 0.95
  clutter_rate: 1.0
  birth_means:
    - [-42.02115439197134, -42.02115439197134, 1.41421356237309515, 1.41421356237309515]
    - [42.02115439197134, -42.02115439197134, -1.41421356237309515, 1.41421356237309515]
    - [42.02115439197134, 42.02115439197134, -1.41421356237309515, -1.41421356237309515]
    - [-42.02115439197134, 42.02115439197134, 1.41421356237309515, -1.41421356237309515]
  birth_weight: 0.0625
  birth_std: [10.0, 10.0, 0.5, 0.5]
  prune_threshold: 1.0e-6
  merge_threshold: 0.2
  fusion_merge_threshold: 4.0
  max_components: 100
  consensus_rounds: null
reconfig:
  edge_budget: 1
  nu: 1.0e-3
  eps_diag: 1.0e-3
  time_limit_s: 60.0
  rel_gap: 1.0e-7
formation:
  d_safe: 10.0
  d_comm: 25.0
  d_sen: 20.0
  box_min: [-50.0, -50.0, 0.0]
  box_max: [50.0, 100.0, 100.0]
  team_target_distance: 15.0
  anneal_iterations: 4000
metrics:
  ospa_c: 5.0
  ospa_p: 1.0
  region: team_fov
faults:
  drop_rate: 0.0       # P: a T-GC packet dropped at the sender (seeded rule, mtt_runtime.packet_drop)
failures:
  mode: none          # none, list ([[step, robot], ...] in events) or every (a random robot every F steps)
  events: []
  every: 50
