"""The drone side of droneshow: one core (stage machine, show program and clock, parameters, MAVFTP,
signing and TIMESYNC answers, failsafes) behind a MAVLink endpoint, flying on an ``Autopilot``
(``fleet.drone.autopilot``): the simulated one in ``sitl/``, or a stock PX4/ArduPilot through MAVSDK.
"""
