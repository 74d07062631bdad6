# A real fleet for `droneshow fly SHOW.yaml --fleet FLEET.yaml` and `droneshow upload SHOWDIR --fleet FLEET.yaml`.
# Several stations (docs/stations.md): each has its own fleet file (its bind, its drones) with the same
# stations: list and broker, and runs `droneshow fly SHOW.yaml --fleet FLEET.yaml --station A --drones 1-250`.
# Every key is optional; the defaults are loopback (127.0.0.1:14550, no broadcast, no signing,
# drones mapped to show slots automatically by the nearest takeoff spot).

# Where the station listens (HOST:PORT). In the field: every interface of the laptop.
bind: "0.0.0.0:14550"

# Fleet-wide messages (RTK corrections, abort) go here instead of to each drone, when set.
broadcast: "192.168.10.255:14555"

# 32 raw bytes, written by `droneshow keygen fleet.key` (mode 0600); relative to this file.
# Every message the station sends is then signed (MAVLink 2 signing).
signing_key_file: fleet.key

# The show firmware the drones run: droneshow (the default) or skybrush (Skybrush's ArduPilot fork,
# docs/skybrush.md: .skyb files, its commands and parameters, its status packets).
firmware: droneshow

# How many drones to wait for, and for how long.
expected_drones: 3
discover_timeout_s: 30

# RTCM3 corrections: file:PATH, tcp:HOST:PORT, serial:DEVICE[@BAUD] or ntrip://USER:PASS@HOST[:PORT]/MOUNT
rtk_source: "serial:/dev/ttyACM0@115200"

# Optional: pin drones to show slots by identity (endpoint + system id). Leave out to map by position.
# Slots are the show's (0-based), also when this station flies only a share of them (--drones).
drones:
  - {slot: 0, endpoint: "192.168.10.11:14555", sysid: 1}
  - {slot: 1, endpoint: "192.168.10.12:14555", sysid: 2}
  - {slot: 2, endpoint: "192.168.10.13:14555", sysid: 3}

# Optional: bridge fleet state, events and operator commands to an MQTT broker (gcs/mqtt.py).
# Commands must carry an HMAC with the signing key above, so signing_key_file is required.
# mqtt:
#   host: 127.0.0.1
#   port: 1883
#   username: station-a
#   password: change-me

# Optional, needs mqtt: several stations fly one show. Every station of the show is listed here (the same
# list in each station's fleet file); they agree on the show and its GPS start time through the broker
# above, each waiting at most agree_timeout_s for the others, and an abort at any of them stops all.
# stations:
#   names: [A, B]
#   agree_timeout_s: 60
