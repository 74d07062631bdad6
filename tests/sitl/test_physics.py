"""Point-mass physics: tracking, limits, landing and falling."""

import numpy as np

from sitl.physics import GRAVITY_MPS2, Airframe, FleetPhysics, FlightMode

DT = 0.04


def test_tracks_a_moving_setpoint_with_feed_forward_within_centimetres():
    physics = FleetPhysics(np.zeros((2, 3)))
    physics.mode[:] = FlightMode.TRACK
    physics.position[:, 2] = 3.0
    omega, radius = 0.5, 5.0  # circle at 2.5 m/s, 1.25 m/s^2
    errors = []
    for step in range(1, 500):
        t = step * DT
        c, s = np.cos(omega * t), np.sin(omega * t)
        # start on the circle's tangent point so that no transient dominates
        physics.setpoint_pos[:] = (radius * s, radius * (1 - c), 3.0)
        physics.setpoint_vel[:] = (radius * omega * c, radius * omega * s, 0.0)
        physics.setpoint_acc[:] = (-radius * omega**2 * s, radius * omega**2 * c, 0.0)
        physics.step(DT)
        # the state after the step belongs to t + DT
        t_end = t + DT
        expected = (radius * np.sin(omega * t_end), radius * (1 - np.cos(omega * t_end)), 3.0)
        if t > 3.0:
            errors.append(np.linalg.norm(physics.position - expected, axis=1).max())
    assert max(errors) < 0.02


def test_speed_and_acceleration_stay_within_the_airframe_limits():
    airframe = Airframe(max_speed_mps=4.0, max_accel_mps2=2.0)
    physics = FleetPhysics(np.zeros((3, 3)), airframe)
    physics.mode[:] = FlightMode.TRACK
    physics.setpoint_pos[:] = [[100.0, 0, 10], [0, -50, 20], [30, 30, 5]]
    speeds, accels = [], []
    previous = physics.velocity.copy()
    for _ in range(400):
        physics.step(DT)
        speeds.append(np.linalg.norm(physics.velocity, axis=1).max())
        accels.append(np.linalg.norm(physics.velocity - previous, axis=1).max() / DT)
        previous = physics.velocity.copy()
    assert max(speeds) <= 4.0 + 1e-9
    assert max(speeds) > 3.9  # it does fly at the limit on a long leg
    assert max(accels) <= 2.0 + 1e-6


def test_land_descends_at_landing_speed_and_reports_touchdown_once():
    physics = FleetPhysics(np.zeros((1, 3)), Airframe(land_speed_mps=1.0))
    physics.position[0, 2] = 3.0
    physics.mode[0] = FlightMode.LAND
    touchdowns = []
    for step in range(200):
        if physics.step(DT)[0]:
            touchdowns.append(step * DT)
        if 1.0 < step * DT < 2.0:
            assert abs(physics.velocity[0, 2] + 1.0) < 0.05
    assert len(touchdowns) == 1
    assert 2.8 < touchdowns[0] < 4.0
    assert physics.mode[0] == FlightMode.GROUND and physics.position[0, 2] == 0.0


def test_a_falling_drone_accelerates_at_g_and_stops_on_the_ground():
    physics = FleetPhysics(np.zeros((2, 3)))
    physics.position[:, 2] = 20.0
    physics.mode[:] = [FlightMode.FALL, FlightMode.TRACK]
    physics.setpoint_pos[1] = (0, 0, 20.0)
    for _ in range(10):
        physics.step(DT)
    assert abs(physics.velocity[0, 2] + GRAVITY_MPS2 * 10 * DT) < 1e-9
    assert abs(physics.position[1, 2] - 20.0) < 1e-6
    for _ in range(100):
        physics.step(DT)
    assert physics.mode[0] == FlightMode.GROUND and physics.position[0, 2] == 0.0


def test_wind_gusts_push_a_hovering_drone_off_its_setpoint_by_a_bounded_amount():
    calm = FleetPhysics(np.zeros((50, 3)))
    windy = FleetPhysics(np.zeros((50, 3)), Airframe(gust_std_mps2=1.0), seed=1)
    for physics in (calm, windy):
        physics.mode[:] = FlightMode.TRACK
        physics.position[:, 2] = physics.setpoint_pos[:, 2] = 10.0
        for _ in range(500):
            physics.step(DT)
    calm_error = np.linalg.norm(calm.position - calm.setpoint_pos, axis=1)
    windy_error = np.linalg.norm(windy.position - windy.setpoint_pos, axis=1)
    assert calm_error.max() < 1e-9
    assert 0.01 < windy_error.mean() < 1.0  # gust std 1 m/s^2 over kp = 9 /s^2 -> ~0.1 m


def _min_jerk_climb(t: float, height_m: float = 4.0, duration_s: float = 4.0):
    """(position, velocity, acceleration) z of a rest-to-rest climb; peak jerk 3.75 m/s^3 (within the planner's 5)."""
    tau = min(max(t / duration_s, 0.0), 1.0)
    z = height_m * (10 * tau**3 - 15 * tau**4 + 6 * tau**5)
    vz = height_m * (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / duration_s
    az = height_m * (60 * tau - 180 * tau**2 + 120 * tau**3) / duration_s**2
    return z, vz, az


def _largest_tracking_error_m(setpoint_interval_s: float) -> float:
    physics = FleetPhysics(np.zeros((1, 3)))
    physics.mode[:] = FlightMode.TRACK
    t, errors = 0.0, []
    while t < 5.0:
        z, vz, az = _min_jerk_climb(t)
        physics.setpoint_pos[0, 2], physics.setpoint_vel[0, 2], physics.setpoint_acc[0, 2] = z, vz, az
        physics.advance(setpoint_interval_s, DT)
        t += setpoint_interval_s
        errors.append(abs(physics.position[0, 2] - _min_jerk_climb(t)[0]))
    return max(errors)


def test_setpoints_given_late_are_carried_forward_so_a_starved_fleet_tracks_as_well():
    on_time_m = _largest_tracking_error_m(DT)
    late_m = _largest_tracking_error_m(0.115)  # a simulator starved to about 9 steps a second
    assert on_time_m < 0.005
    assert late_m < 0.006  # holding the acceleration over the step (no jerk) gave 12 mm


def test_advance_covers_exactly_the_elapsed_time_in_steps_no_longer_than_asked():
    physics = FleetPhysics(np.zeros((1, 3)))
    physics.position[0, 2] = 100.0
    physics.mode[0] = FlightMode.FALL
    physics.advance(0.37, DT)  # ten steps of 37 ms
    assert abs(physics.velocity[0, 2] + GRAVITY_MPS2 * 0.37) < 1e-9
    assert abs(physics.position[0, 2] - (100.0 - 0.5 * GRAVITY_MPS2 * 0.37**2)) < 1e-9
