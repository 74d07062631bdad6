# On lossy Wi-Fi (as lossy-wifi.yaml), drone 42 alone loses RTK corrections for 30 s, 60 s after the
# fleet started (mid-show for the demo). Under the demo's rtk_loss: hold it holds, and the station
# holds the whole show with it, so that no drone flies into it.
fleet:
  link:
    loss_up: 0.2
    loss_down: 0.2
    latency_s: 0.02
    jitter_s: 0.06
drones:
  42:
    rtk_outages:
      - {start_s: 60.0, duration_s: 30.0}
