# Drone 3 reboots 6 s after the simulated fleet started: with `droneshow rehearse` that is after the
# upload and before the GPS start (countdown 10 s). It is silent for 2 s, then back disarmed in stage
# IDLE with its show file, key and persistent parameters, and SHOW_AUTH / SHOW_START_* cleared
# (docs/contracts.md, "Key provisioning and reboots"). The station must notice and re-check it.
drones:
  3:
    reboot_at_s: 6.0
    reboot_s: 2.0
