"""pymavlink's mavutil as a second, independent peer of the simulated stock autopilots: the details of
HEARTBEAT, modes (mavutil's own PX4 and ArduPilot mode tables), COMMAND_ACK results, parameter
encodings and type_mask, checked against the physics' truth.

mavutil blocks, so each of its calls runs in a thread while the fleet runs in the event loop.
"""

from __future__ import annotations

import asyncio
import struct
import time

import numpy as np
from pymavlink import mavutil

from sitl.fleet import SimFleet
from sitl.physics import FlightMode as PhysicsMode

M = mavutil.mavlink
TIMEOUT_S = 5.0
IGNORE_POSITION, IGNORE_VELOCITY, IGNORE_ACCELERATION = 0b111, 0b111 << 3, 0b111 << 6
IGNORE_YAW = M.POSITION_TARGET_TYPEMASK_YAW_IGNORE | M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE


class Peer:
    """One mavutil ground station on a drone's port (blocking calls: run them with ``asyncio.to_thread``)."""

    def __init__(self, port: int) -> None:
        self.master = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255, source_component=190)
        self.master.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        self.texts: list[str] = []
        """Every STATUSTEXT seen so far."""

    def receive(self, kind: str, predicate=lambda m: True, timeout_s: float = TIMEOUT_S):
        deadline = time.monotonic() + timeout_s
        while (remaining := deadline - time.monotonic()) > 0:
            message = self.master.recv_match(blocking=True, timeout=remaining)
            if message is not None and message.get_type() == "STATUSTEXT":
                self.texts.append(message.text)
            if message is not None and message.get_type() == kind and predicate(message):
                return message
        raise TimeoutError(f"no {kind} in {timeout_s} s")

    def heartbeat(self, predicate=lambda m: True):
        return self.receive("HEARTBEAT", predicate)

    def command(self, command: int, *params: float):
        """COMMAND_LONG to system 1 and the COMMAND_ACK that answers it."""
        return self.command_to(1, command, *params)

    def command_to(self, system_id: int, command: int, *params: float):
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        self.master.mav.command_long_send(system_id, 1, command, 0, *p)
        return self.receive("COMMAND_ACK", lambda a: a.command == command)

    def position_target(self, type_mask: int, position=(0.0, 0.0, 0.0), velocity=(0.0, 0.0, 0.0)) -> None:
        """One SET_POSITION_TARGET_LOCAL_NED (NED vectors)."""
        self.master.mav.set_position_target_local_ned_send(0, 1, 1, M.MAV_FRAME_LOCAL_NED, type_mask, *position, *velocity, 0, 0, 0, 0, 0)

    def param(self, name: str):
        self.master.mav.param_request_read_send(1, 1, name.encode(), -1)
        return self.receive("PARAM_VALUE", lambda p: p.param_id == name)


async def run(call, *args):
    return await asyncio.wait_for(asyncio.to_thread(call, *args), 2 * TIMEOUT_S)


async def test_px4_heartbeat_modes_offboard_entry_and_a_velocity_only_setpoint():
    async with SimFleet(1, gcs=("127.0.0.1", 9), autopilot="px4") as fleet:
        peer = Peer(fleet.endpoints[0][1])
        hb = await run(peer.heartbeat)
        assert (hb.autopilot, hb.type, hb.system_status) == (M.MAV_AUTOPILOT_PX4, M.MAV_TYPE_QUADROTOR, M.MAV_STATE_STANDBY)
        assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
        assert mavutil.mode_string_v10(hb) == "LOITER"  # PX4's Hold is AUTO_LOITER
        assert (await run(peer.command, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)).result == M.MAV_RESULT_ACCEPTED
        version = await run(peer.receive, "AUTOPILOT_VERSION")
        assert version.capabilities & M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
        # disarmed, PX4 takes any mode as the intention; arming in offboard needs the setpoint stream
        offboard = (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0)
        assert (await run(peer.command, M.MAV_CMD_DO_SET_MODE, *offboard)).result == M.MAV_RESULT_ACCEPTED
        assert (await run(peer.command, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)).result == M.MAV_RESULT_TEMPORARILY_REJECTED
        assert any("offboard" in text for text in peer.texts)
        await run(peer.master.set_mode, "LOITER")  # mavutil's PX4 mode table
        assert (await run(peer.command, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)).result == M.MAV_RESULT_ACCEPTED
        assert (await run(peer.command, M.MAV_CMD_DO_SET_MODE, *offboard)).result == M.MAV_RESULT_TEMPORARILY_REJECTED
        climb = IGNORE_POSITION | IGNORE_ACCELERATION | IGNORE_YAW
        for _ in range(3):  # a stream, as PX4 needs before it enters offboard
            await run(peer.position_target, climb, (0, 0, 0), (0.0, 0.0, -1.0))
        assert (await run(peer.command, M.MAV_CMD_DO_SET_MODE, *offboard)).result == M.MAV_RESULT_ACCEPTED
        hb = await run(peer.heartbeat, lambda h: mavutil.mode_string_v10(h) == "OFFBOARD")
        assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED and hb.system_status == M.MAV_STATE_ACTIVE
        await fleet.wait_until(lambda f: f.world.physics.position[0, 2] > 0.5, TIMEOUT_S)
        assert abs(fleet.world.physics.velocity[0, 2] - 1.0) < 0.05  # velocity only: climbing at 1 m/s, no position hold
        assert np.linalg.norm(fleet.world.physics.velocity[0, :2]) < 0.05
        assert (await run(peer.command, M.MAV_CMD_COMPONENT_ARM_DISARM, 0)).result == M.MAV_RESULT_TEMPORARILY_REJECTED  # in the air
        assert fleet.vehicles[0].armed


async def test_px4_params_are_bytewise_and_arducopter_params_are_cast():
    async with SimFleet(2, gcs=("127.0.0.1", 9), autopilot="px4") as px4, SimFleet(1, gcs=("127.0.0.1", 9), autopilot="ardupilot") as copter:
        px4_peer, copter_peer = Peer(px4.endpoints[0][1]), Peer(copter.endpoints[0][1])
        action = await run(px4_peer.param, "COM_OBL_RC_ACT")
        assert action.param_type == M.MAV_PARAM_TYPE_INT32 and struct.pack("<f", action.param_value) == struct.pack("<i", 0)
        rtl_alt = await run(copter_peer.param, "RTL_ALT")
        assert rtl_alt.param_type == M.MAV_PARAM_TYPE_INT32 and rtl_alt.param_value == 1500.0
        copter_peer.master.mav.param_set_send(1, 1, b"RTL_ALT", 2500.0, M.MAV_PARAM_TYPE_INT32)
        assert (await run(copter_peer.receive, "PARAM_VALUE", lambda p: p.param_id == "RTL_ALT")).param_value == 2500.0
        assert copter.vehicles[0].params["RTL_ALT"] == 2500
        copter_peer.master.mav.param_set_send(1, 1, b"GUID_TIMEOUT", 99.0, M.MAV_PARAM_TYPE_REAL32)  # out of range: kept
        assert (await run(copter_peer.receive, "PARAM_VALUE", lambda p: p.param_id == "GUID_TIMEOUT")).param_value == 3.0


async def test_arducopter_heartbeat_set_mode_takeoff_only_in_guided_and_a_velocity_target_stops_after_guid_timeout():
    async with SimFleet(1, gcs=("127.0.0.1", 9), autopilot="ardupilot") as fleet:
        peer = Peer(fleet.endpoints[0][1])
        hb = await run(peer.heartbeat)
        assert (hb.autopilot, hb.type, hb.custom_mode) == (M.MAV_AUTOPILOT_ARDUPILOTMEGA, M.MAV_TYPE_QUADROTOR, 0)
        assert mavutil.mode_string_v10(hb) == "STABILIZE"
        assert (await run(peer.command, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)).result == M.MAV_RESULT_ACCEPTED
        assert (await run(peer.command, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 2.0)).result == M.MAV_RESULT_FAILED  # not GUIDED
        peer.master.mav.set_mode_send(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4)  # the SET_MODE message, GUIDED
        ack = await run(peer.receive, "COMMAND_ACK", lambda a: a.command == M.MAVLINK_MSG_ID_SET_MODE)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        assert mavutil.mode_string_v10(await run(peer.heartbeat, lambda h: h.custom_mode == 4)) == "GUIDED"
        assert (await run(peer.command, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 2.0)).result == M.MAV_RESULT_ACCEPTED
        await fleet.wait_until(lambda f: abs(f.world.physics.position[0, 2] - 2.0) < 0.05 and abs(f.world.physics.velocity[0, 2]) < 0.05, 10.0)
        assert (await run(peer.command, M.MAV_CMD_COMPONENT_ARM_DISARM, 0)).result == M.MAV_RESULT_FAILED  # flying
        peer.master.mav.param_set_send(1, 1, b"GUID_TIMEOUT", 1.0, M.MAV_PARAM_TYPE_REAL32)
        await run(peer.receive, "PARAM_VALUE", lambda p: p.param_id == "GUID_TIMEOUT")
        await run(peer.position_target, 0b110 | IGNORE_VELOCITY | IGNORE_ACCELERATION | IGNORE_YAW, (5.0, 0, 0))  # x alone
        await run(peer.param, "GUID_TIMEOUT")  # answered after the target before it was handled
        assert fleet.vehicles[0].guided_target is None  # a position with an axis ignored is ignored: nothing to fly
        await run(peer.position_target, IGNORE_POSITION | IGNORE_ACCELERATION | IGNORE_YAW, (0, 0, 0), (0.0, 1.0, 0.0))  # 1 m/s east
        await fleet.wait_until(lambda f: abs(f.world.physics.velocity[0, 0] - 1.0) < 0.05, TIMEOUT_S)
        moving_since = asyncio.get_running_loop().time()
        await fleet.wait_until(lambda f: np.linalg.norm(f.world.physics.velocity[0]) < 0.05, TIMEOUT_S)
        assert asyncio.get_running_loop().time() - moving_since < 2.0  # stopped GUID_TIMEOUT (1 s) after the target
        assert fleet.world.physics.mode[0] == PhysicsMode.TRACK and abs(fleet.world.physics.position[0, 2] - 2.0) < 0.1


async def test_px4_motor_failure_keeps_talking_and_falls_while_a_dead_drone_goes_silent():
    from sitl.faults import faults_from_dict

    faults = faults_from_dict({"drones": {0: {"motor_failure_at_s": 6.0}, 1: {"die_at_s": 6.0}}})
    async with SimFleet(2, gcs=("127.0.0.1", 9), autopilot="px4", faults=faults) as fleet:
        peers = [Peer(port) for _, port in fleet.endpoints]
        for system_id, peer in enumerate(peers, start=1):
            peer.master.target_system = system_id
            await run(peer.heartbeat)
            await run(peer.command_to, system_id, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            assert (await run(peer.command_to, system_id, M.MAV_CMD_NAV_TAKEOFF, *[float("nan")] * 7)).result == M.MAV_RESULT_ACCEPTED
        await fleet.wait_until(lambda f: (f.world.physics.position[:, 2] > 2.0).all(), 8.0)
        await fleet.wait_until(lambda f: (f.world.physics.mode == PhysicsMode.GROUND).all(), 10.0)  # both fell
        critical_and_disarmed = lambda h: h.system_status == M.MAV_STATE_CRITICAL and not h.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED  # noqa: E731
        await run(peers[0].heartbeat, critical_and_disarmed)  # disarmed on the ground, still talking
        status = await run(peers[0].receive, "SYS_STATUS")
        assert not status.onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
        assert not status.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK
        assert "motor failure" in peers[0].texts
        while peers[1].master.recv_match(blocking=False) is not None:  # drain what arrived before the death
            pass
        silent = await asyncio.to_thread(lambda: peers[1].master.recv_match(type="HEARTBEAT", blocking=True, timeout=2.0))
        assert silent is None


async def stream_targets(peer: Peer, type_mask: int, position_ned: list[float], velocity_ned=(0.0, 0.0, 0.0), period_s: float = 0.1) -> None:
    """SET_POSITION_TARGET_LOCAL_NED to ``position_ned`` (read each time: change it to move the target)
    every ``period_s`` (cancel to stop), as an agent would."""
    while True:
        await run(peer.position_target, type_mask, tuple(position_ned), velocity_ned)
        await asyncio.sleep(period_s)


async def test_px4_geofence_holds_once_the_drone_crosses_gf_max_hor_dist_though_setpoints_lead_on():
    async with SimFleet(1, gcs=("127.0.0.1", 9), autopilot="px4") as fleet:
        peer = Peer(fleet.endpoints[0][1])
        await run(peer.heartbeat)
        peer.master.mav.param_set_send(1, 1, b"GF_MAX_HOR_DIST", 5.0, M.MAV_PARAM_TYPE_REAL32)
        await run(peer.receive, "PARAM_VALUE", lambda p: p.param_id == "GF_MAX_HOR_DIST")
        await run(peer.command, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        await run(peer.command, M.MAV_CMD_NAV_TAKEOFF, *[float("nan")] * 7)
        await fleet.wait_until(lambda f: f.world.physics.position[0, 2] > 2.3, 8.0)
        position_only = IGNORE_VELOCITY | IGNORE_ACCELERATION | IGNORE_YAW
        streamer = asyncio.create_task(stream_targets(peer, position_only, [0.0, 12.0, -2.5]))  # 12 m east
        try:
            await fleet.wait_until(lambda f: f.vehicles[0].offboard_signal(), TIMEOUT_S)  # the stream PX4 needs first
            assert (await run(peer.command, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6)).result == M.MAV_RESULT_ACCEPTED
            await run(peer.heartbeat, lambda h: mavutil.mode_string_v10(h) == "LOITER" and h.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
            await fleet.wait_until(lambda f: np.linalg.norm(f.world.physics.velocity[0]) < 0.05, TIMEOUT_S)
        finally:
            streamer.cancel()
        east = float(fleet.world.physics.position[0, 0])
        assert 5.0 < east < 8.5, f"held {east:.2f} m east (GF_MAX_HOR_DIST 5 m; braking from 6 m/s at 6 m/s^2 takes 3 m)"
        assert fleet.vehicles[0].fence.breaches == 1 and "Geofence breached" in peer.texts


async def test_px4_offboard_from_the_ground_stays_down_until_the_setpoint_climbs_and_disarms_after_landing_on_it():
    async with SimFleet(1, gcs=("127.0.0.1", 9), autopilot="px4") as fleet:
        peer = Peer(fleet.endpoints[0][1])
        await run(peer.heartbeat)
        peer.master.mav.param_set_send(1, 1, b"COM_DISARM_PRFLT", 3.0, M.MAV_PARAM_TYPE_REAL32)  # shorter than the flight
        await run(peer.receive, "PARAM_VALUE", lambda p: p.param_id == "COM_DISARM_PRFLT")
        target = [0.0, 0.0, 0.0]  # NED: on the ground where it stands
        position_only = IGNORE_VELOCITY | IGNORE_ACCELERATION | IGNORE_YAW
        streamer = asyncio.create_task(stream_targets(peer, position_only, target))
        physics = fleet.world.physics
        try:
            await fleet.wait_until(lambda f: f.vehicles[0].offboard_signal(), TIMEOUT_S)  # the stream PX4 needs first
            await run(peer.command, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6)
            assert (await run(peer.command, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)).result == M.MAV_RESULT_ACCEPTED
            state = await run(peer.receive, "EXTENDED_SYS_STATE")
            assert state.landed_state == M.MAV_LANDED_STATE_ON_GROUND and physics.mode[0] == PhysicsMode.GROUND
            target[2] = -3.0
            await fleet.wait_until(lambda f: abs(physics.position[0, 2] - 3.0) < 0.1, 8.0)
            target[2] = 0.0
            await fleet.wait_until(lambda f: physics.mode[0] == PhysicsMode.GROUND, 8.0)
            landed_s = asyncio.get_running_loop().time()
            await fleet.wait_until(lambda f: not f.vehicles[0].armed, 4.0)
            assert asyncio.get_running_loop().time() - landed_s > 1.8  # COM_DISARM_LAND (2 s), not COM_DISARM_PRFLT: it flew
        finally:
            streamer.cancel()


async def test_arducopter_fence_ceiling_brakes_a_guided_climb():
    async with SimFleet(1, gcs=("127.0.0.1", 9), autopilot="ardupilot") as fleet:
        peer = Peer(fleet.endpoints[0][1])
        await run(peer.heartbeat)
        for name, value in ((b"FENCE_ENABLE", 1.0), (b"FENCE_ACTION", 4.0), (b"FENCE_ALT_MAX", 10.0)):  # BRAKE at 10 m
            peer.master.mav.param_set_send(1, 1, name, value, M.MAV_PARAM_TYPE_REAL32)
            await run(peer.receive, "PARAM_VALUE", lambda p, n=name.decode(): p.param_id == n)
        await run(peer.master.set_mode_apm, "GUIDED")  # mavutil's ArduCopter mode table
        await run(peer.heartbeat, lambda h: mavutil.mode_string_v10(h) == "GUIDED")
        await run(peer.command, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        await run(peer.command, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 2.0)
        await fleet.wait_until(lambda f: f.world.physics.position[0, 2] > 1.9, 8.0)
        await run(peer.position_target, IGNORE_VELOCITY | IGNORE_ACCELERATION | IGNORE_YAW, (0.0, 0.0, -20.0))
        await run(peer.param, "FENCE_ALT_MAX")  # answered after the target before it was handled
        assert fleet.vehicles[0].guided_target is None  # a destination above the ceiling is refused
        climb = IGNORE_POSITION | IGNORE_ACCELERATION | IGNORE_YAW
        streamer = asyncio.create_task(stream_targets(peer, climb, [0.0, 0.0, 0.0], (0.0, 0.0, -2.0)))  # 2 m/s up
        try:
            await run(peer.heartbeat, lambda h: mavutil.mode_string_v10(h) == "BRAKE")
        finally:
            streamer.cancel()
        await fleet.wait_until(lambda f: np.linalg.norm(f.world.physics.velocity[0]) < 0.05, TIMEOUT_S)
        assert 10.0 < fleet.world.physics.position[0, 2] < 11.0  # braked just above the 10 m ceiling
        assert "Fence breached" in peer.texts


async def guided_takeoff(peer: Peer, fleet: SimFleet):
    """GUIDED (mavutil's ArduCopter mode table), arm, NAV_TAKEOFF to 2 m; the fleet's physics once it is there."""
    await run(peer.master.set_mode_apm, "GUIDED")
    await run(peer.heartbeat, lambda h: mavutil.mode_string_v10(h) == "GUIDED")
    await run(peer.command, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    await run(peer.command, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 2.0)
    await fleet.wait_until(lambda f: f.world.physics.position[0, 2] > 1.9, 8.0)
    return fleet.world.physics


async def test_arducopter_brought_down_by_guided_targets_disarms_disarm_delay_after_landing():
    async with SimFleet(1, gcs=("127.0.0.1", 9), autopilot="ardupilot") as fleet:
        peer = Peer(fleet.endpoints[0][1])
        await run(peer.heartbeat)
        peer.master.mav.param_set_send(1, 1, b"DISARM_DELAY", 2.0, M.MAV_PARAM_TYPE_INT8)
        assert (await run(peer.receive, "PARAM_VALUE", lambda p: p.param_id == "DISARM_DELAY")).param_value == 2.0
        physics = await guided_takeoff(peer, fleet)
        down = [physics.position[0, 1], physics.position[0, 0], 0.0]  # NED, onto the ground where it is
        streamer = asyncio.create_task(stream_targets(peer, IGNORE_YAW, down))  # position + zero velocity and acceleration
        try:
            await fleet.wait_until(lambda f: physics.mode[0] == PhysicsMode.GROUND, 10.0)
            landed_s = asyncio.get_running_loop().time()
            assert fleet.vehicles[0].armed
            await fleet.wait_until(lambda f: not f.vehicles[0].armed, 4.0)
            assert asyncio.get_running_loop().time() - landed_s > 1.8  # DISARM_DELAY, not at once
        finally:
            streamer.cancel()


async def test_arducopter_gcs_failsafe_lands_a_guided_drone_fs_gcs_timeout_after_sysid_mygcs_falls_silent():
    async with SimFleet(1, gcs=("127.0.0.1", 9), autopilot="ardupilot") as fleet:
        peer = Peer(fleet.endpoints[0][1])  # a GCS heartbeat from system 255 (Copter's default SYSID_MYGCS)
        await run(peer.heartbeat)
        beating = asyncio.create_task(beat(peer))
        for name, value, kind in ((b"FS_GCS_ENABLE", 5.0, M.MAV_PARAM_TYPE_INT8), (b"FS_GCS_TIMEOUT", 2.0, M.MAV_PARAM_TYPE_REAL32)):
            peer.master.mav.param_set_send(1, 1, name, value, kind)
            assert (await run(peer.receive, "PARAM_VALUE", lambda p, n=name.decode(): p.param_id == n)).param_value == value
        physics = await guided_takeoff(peer, fleet)
        hover = [physics.position[0, 1], physics.position[0, 0], -physics.position[0, 2]]
        streamer = asyncio.create_task(stream_targets(peer, IGNORE_VELOCITY | IGNORE_ACCELERATION | IGNORE_YAW, hover))
        try:
            await asyncio.sleep(3.0)  # heartbeats keep coming: longer than FS_GCS_TIMEOUT, and no failsafe
            assert fleet.vehicles[0].mode.name == "GUIDED" and not fleet.vehicles[0].gcs_failsafe
            beating.cancel()
            silent_s = asyncio.get_running_loop().time()
            await run(peer.heartbeat, lambda h: mavutil.mode_string_v10(h) == "LAND")  # the position targets go on
            assert 2.0 <= asyncio.get_running_loop().time() - silent_s < 3.5
            await fleet.wait_until(lambda f: not f.vehicles[0].armed, 10.0)
            assert physics.position[0, 2] < 0.1 and "GCS Failsafe" in peer.texts
        finally:
            beating.cancel()
            streamer.cancel()


async def beat(peer: Peer, period_s: float = 0.5) -> None:
    while True:
        peer.master.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        await asyncio.sleep(period_s)
