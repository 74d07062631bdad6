# Bad Wi-Fi on every drone: 30 % loss each way, 60-160 ms latency (60 ms + 0..100 ms jitter),
# 5 % duplicated and 5 % reordered datagrams, one byte flipped in 12 % of datagrams (0.3 % of the
# bytes of the average 38-byte telemetry datagram). No drone's clock is off. On top of the link:
# drone 3 reboots before the start (during discovery), every drone loses RTK corrections for 8 s
# (the receiver keeps the fix for 5 s after the last correction, so about 3 s without it), drone 17
# dies and drone 63 loses a motor. With `droneshow rehearse` the demo show starts 80-100 s after the
# fleet did on this link (the upload alone takes about 16 s), so these fall mid-show.
# Times are seconds since the simulated fleet started.
fleet:
  link:
    loss_up: 0.3
    loss_down: 0.3
    latency_s: 0.06
    jitter_s: 0.1
    duplicate: 0.05
    reorder: 0.05
    corrupt: 0.12
  rtk_outages:
    - {start_s: 100.0, duration_s: 8.0}
drones:
  3:
    reboot_at_s: 6.0
    reboot_s: 2.0
  17:
    die_at_s: 110.0
  63:
    motor_failure_at_s: 115.0
