"""Benchmark: what the stock-autopilot simulation costs against droneshow's own firmware, per drone.

    python benchmarks/stock_sitl.py [--drones 40] [--seconds 15]

Each fleet runs in this process with its default streams, while one sender streams a
SET_POSITION_TARGET_LOCAL_NED (position + velocity + acceleration, a hover) to every drone at
25 Hz, as onboard agents would. The stock drones are first put in the air through MAVLink
(PX4: setpoints, Offboard, arm; ArduPilot: GUIDED, arm, NAV_TAKEOFF), so they fly the setpoints;
droneshow's firmware ignores them, so its row is the baseline of the same load. The table gives
the process CPU (% of one core, sender included), per drone, and the physics loop lag.
"""

from __future__ import annotations

import argparse
import asyncio
import socket
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from fleet.mavlink.codec import make_mavlink, mavlink2  # noqa: E402
from sitl.fleet import SimFleet  # noqa: E402

SETPOINT_RATE_HZ = 25.0
WARMUP_S = 3.0
HOVER_M = 2.0
TYPE_MASK = mavlink2.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE


def command(mav, system_id: int, command_id: int, *params: float) -> bytes:
    p = [float(v) for v in params] + [0.0] * (7 - len(params))
    return mav.command_long_encode(system_id, 1, command_id, 0, *p).pack(mav)


def setpoint(mav, system_id: int, north: float, east: float) -> bytes:
    return mav.set_position_target_local_ned_encode(
        0, system_id, 1, mavlink2.MAV_FRAME_LOCAL_NED, TYPE_MASK, north, east, -HOVER_M, 0, 0, 0, 0, 0, 0, 0, 0
    ).pack(mav)


def takeoff_frames(mav, autopilot: str | None, system_id: int) -> list[bytes]:
    """What puts a drone of ``autopilot`` in the air under external setpoints (nothing for droneshow's firmware)."""
    if autopilot == "px4":
        return [command(mav, system_id, mavlink2.MAV_CMD_DO_SET_MODE, mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6),
                command(mav, system_id, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1)]  # fmt: skip
    if autopilot == "ardupilot":
        return [command(mav, system_id, mavlink2.MAV_CMD_DO_SET_MODE, mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4),
                command(mav, system_id, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1),
                command(mav, system_id, mavlink2.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, HOVER_M)]  # fmt: skip
    return []


async def measure(autopilot: str | None, drones: int, seconds: float) -> dict:
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # the fleet's ground station: receives, never read
    sink.bind(("127.0.0.1", 0))
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sender.setblocking(False)
    mav = make_mavlink(245, 191)
    async with SimFleet(drones, gcs=sink.getsockname(), autopilot=autopilot, record=False) as fleet:
        frames = []
        for k, (host, port) in enumerate(fleet.endpoints):
            east, north, _ = fleet.world.physics.position[k].tolist()
            frames.append((setpoint(mav, k + 1, north, east), (host, port), takeoff_frames(mav, autopilot, k + 1)))
        loop = asyncio.get_running_loop()
        start = loop.time()
        tick = 0
        cpu0 = wall0 = None
        while (elapsed := loop.time() - start) < WARMUP_S + seconds:
            for frame, address, takeoff in frames:
                sender.sendto(frame, address)
                if tick == int(SETPOINT_RATE_HZ) // 2:  # after half a second of setpoints
                    for extra in takeoff:
                        sender.sendto(extra, address)
            if cpu0 is None and elapsed >= WARMUP_S:
                fleet.lag_samples_s.clear()
                cpu0, wall0 = time.process_time(), time.monotonic()
            tick += 1
            await asyncio.sleep(max(0.0, start + tick / SETPOINT_RATE_HZ - loop.time()))
        cpu = (time.process_time() - cpu0) / (time.monotonic() - wall0)
        airborne = int(np.count_nonzero(fleet.world.physics.mode != 0))
        lags_ms = np.array(fleet.lag_samples_s) * 1000
    sink.close()
    sender.close()
    return {"cpu": cpu, "airborne": airborne, "lag_ms": lags_ms}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drones", type=int, default=40)
    parser.add_argument("--seconds", type=float, default=15.0)
    args = parser.parse_args()
    print(f"{args.drones} drones, {SETPOINT_RATE_HZ:.0f} Hz setpoints to each, {args.seconds:.0f} s measured after {WARMUP_S:.0f} s")
    print(f"{'autopilot':24} {'airborne':>8} {'CPU %':>7} {'per drone %':>12} {'lag p50 ms':>11} {'lag p99 ms':>11}")
    for autopilot in (None, "px4", "ardupilot"):
        r = asyncio.run(measure(autopilot, args.drones, args.seconds))
        name = autopilot or "droneshow firmware (baseline)"
        lag = r["lag_ms"]
        print(f"{name:24} {r['airborne']:>8} {100 * r['cpu']:7.1f} {100 * r['cpu'] / args.drones:12.2f} "
              f"{np.percentile(lag, 50):11.2f} {np.percentile(lag, 99):11.2f}")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
