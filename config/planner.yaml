# Planner defaults. Every key is validated when loaded (planner/config.py); errors name the key.
method: scheduled-lines      # scheduled-lines (default) | paper
assignment: index            # index | min-sum | bottleneck  (initial drone -> target assignment)
dt_s: 0.04                   # waypoint period, seconds (25 Hz)

limits:
  min_separation_m: 2.5
  vmax_mps: 3.0
  amax_mps2: 3.0
  jmax_mps3: 5.0             # null disables the jerk limit (the paper has none)

# The paper's method ("Path Planning for Dense Drone Formation Based on Modified APF"), eqs. (6)-(20).
paper:
  epsilon: 5.0               # attraction gain, eq. (6)
  eta1: 5.0                  # outer repulsion gain, rho1 < d <= rho2, eq. (16)
  eta2: 200.0                # inner repulsion gain, d <= rho1, eq. (16)
  rho1_m: 2.5                # inner layer radius
  rho2_m: 3.5                # outer layer radius (repulsion is zero beyond)
  step_cap_m: 0.12           # step length clamp, eq. (15): 3 m/s at 25 Hz
  seed_distance_m: 0.05      # D_start and D_end are floored at this distance so a drone can leave and arrive
  arrival_radius_m: 0.02     # a drone this close to its target snaps onto it once it stops closing in
  max_iterations: 20000      # the plan fails with a clear error if it has not converged by then

# The default method, scheduled-lines (docs/planner.md); planner/scheduled.py validates these keys.
scheduled:
  exponent: 3.0              # p of the sum of L^p that the bottleneck-capped assignment minimises
  limit_margin: 0.995        # legs are planned at this fraction of vmax, amax and jmax
  separation_margin_m: 0.02  # scheduled clearance above min_separation_m
  delay_step_s: 0.04         # departure delays are multiples of this (whole samples)
  max_delay_factor: 1.0      # longest delay tried, as a multiple of the duration bound
  exchange_slack: 0.05       # a repair exchange may lengthen a leg to (1 + this) x the bottleneck
  repair_rounds: 2           # reschedules with the late drones first (0: none)
  repair_above: 0.05         # ... only while the duration exceeds the bound by more than this fraction
  search_drones: 300         # then the chain search (target exchanges) may reschedule this many drone departures in all
  late_above: 0.15           # a plan longer than (1 + this) x the bound misses the target ...
  search_drones_late: 2000   # ... and the search may reschedule this many until it is within it (both 0: no search)
  bend_above: 0.03           # a straight plan longer than (1 + this) x the bound also tries synchronised legs (shorter kept)
  bend_above_drones: 1000    # ... with more drones, only one over late_above does (at 2,000: +11-15 s of CPU, none shorter)
  capped: true               # ingredients, switchable for the ablation
  delays: true
  ordering_rules: true
  jerk_limited: true
  in_step: false             # stretch legs to arrive together (measured slower)
