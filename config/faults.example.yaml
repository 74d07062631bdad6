# Fault plan for `droneshow sitl --faults FILE` (see sitl/faults.py).
# `fleet` applies to every drone; `drones` overrides keys per 0-based drone index
# (a drone's `link` keys are laid over the fleet-wide `link` keys).
# Times are seconds since the simulated fleet started.
fleet:
  link:
    loss_up: 0.01        # probability a ground -> drone datagram is dropped
    loss_down: 0.01      # probability a drone -> ground datagram is dropped
    latency_s: 0.005     # added to every datagram, both directions
    jitter_s: 0.005      # extra uniform 0..jitter_s delay
    duplicate: 0.0       # probability a datagram arrives twice
    reorder: 0.0         # probability a datagram is held back behind the next one
    corrupt: 0.0         # probability one byte of a datagram is flipped
drones:
  3:
    clock_offset_s: 0.2            # GNSS clock 200 ms ahead
  5:
    rtk_outages:
      - {start_s: 30.0, duration_s: 10.0}
  7:
    battery_drain_pct_per_min: 60.0
  11:
    die_at_s: 120.0                # stops answering and falls
  13:
    motor_failure_at_s: 150.0      # keeps talking, falls, reports ERROR
    link: {loss_down: 0.2}
  15:
    reboot_at_s: 6.0               # reboots (silent for reboot_s), back disarmed with SHOW_AUTH/START cleared
    reboot_s: 2.0
