# The paper's simulation values (Simulation section); the values the paper leaves open are marked "not in the paper".
# Values the paper does not give are marked "not in the paper" and chosen here.
world:
  box_min: [-50.0, -50.0]
  box_max: [50.0, 50.0]
  dt: 1.0
  steps: 200            # not in the paper
targets:
  birth_rate: 1.0       # Poisson lambda = 1 per step, over the four corners
  birth_spread: 10.0    # folded Gaussian, sigma 10: 86% of births within 20 m of the corner
  speed: 2.0            # not in the paper [m/s]
  process_noise: 0.001  # not in the paper; small, so paths are nearly straight lines
  p_survival: 0.98
sensor:
  p_detect: 0.95
  R: [[1.0, 0.0], [0.0, 1.0]]   # not in the paper ("the same H and R for each robot")
  clutter_rate: 2.0     # not in the paper [returns per scan]
  fov_radius: 20.0      # d_sen
robots:
  box_min: [-50.0, -50.0, 0.0]
  box_max: [50.0, 100.0, 100.0]
  max_speed: 5.0        # not in the paper [m/step]
  initial_spacing: 20.0 # within [d_s, d_mc] = [10, 25]
  altitude: 20.0
degradation:
  mode: every           # a random robot every f steps
  every: 20             # f: not in the paper
  events: []
  magnitude: 5.0        # not in the paper [m^2]
filter:
  dt: 1.0
  process_noise: 0.01   # not in the paper; tuning: above the truth's 0.001. 0.003 measured the same
                        # on average (5 robots, GMF, 8 seeds: mean OSPA 2.50 vs 2.52), so kept
  p_survival: 0.98
  p_detect: 0.95
  clutter_rate: 2.0
  # corner_birth_model(world, targets): corners moved sigma*sqrt(2/pi) inward, speed toward
  # the opposite corner, weight birth_rate / 4 per corner.
  birth_means:
    - [-42.02115439197134, -42.02115439197134, 1.41421356237309515, 1.41421356237309515]
    - [42.02115439197134, -42.02115439197134, -1.41421356237309515, 1.41421356237309515]
    - [42.02115439197134, 42.02115439197134, -1.41421356237309515, -1.41421356237309515]
    - [-42.02115439197134, 42.02115439197134, 1.41421356237309515, -1.41421356237309515]
  birth_weight: 0.25    # not in the paper: the truth's lambda / 4. 0.1 and 0.5 were tried
                        # (5 robots, GMF, seed 11: 2.90 and 2.39 vs 2.65); 0.5 overstates the
                        # births twice and only offsets GMF's low cardinality, so not taken
  birth_std: [10.0, 10.0, 0.5, 0.5]
  prune_threshold: 1.0e-6
  merge_threshold: 0.2
  fusion_merge_threshold: 4.0
  max_components: 100   # not in the paper; the cap keeps the total weight (gmphd.cap)
  consensus_rounds: null  # L = ceil(n / 2)
reconfig:
  edge_budget: 1        # e = 1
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
  team_target_distance: 15.0  # E: not in the paper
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
