"""The onboard agent (``fleet.drone.mavsdk_autopilot``, ``droneshow agent``) flying simulated stock PX4 and ArduPilot
through MAVSDK: its clock, frame checks and watchdog on one drone, whole ``rehearse --agents`` shows, and its faults.

The single-drone tests run the stock simulation on its own thread (its own event loop), so that the agent's loop
can be stalled while the autopilot keeps flying. Keep this file at 16 or fewer MAVSDK instances per process.
"""

from __future__ import annotations

import asyncio
import json
import logging
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mavsdk")
stock = pytest.importorskip("sitl.stock")

from fleet.drone.agent import SETPOINT_PERIOD_S, Agent
from fleet.drone.autopilot import Activity
from fleet.drone.mavsdk_autopilot import AGENT_SYSTEM_ID, SETPOINT_STALL_S, MavsdkAutopilot
from gcs.assets import assets_from_plan, show_plan_from
from gcs.cli.rehearse import BUNDLED_CAPTURE, rehearse
from gcs.rehearse_agents import AgentFaults, AgentOptions, clock_changes, setpoint_delay_s, wire_spacing_ms
from sitl.fleet import SimFleet

from showkit import ring_show_yaml
from testkit import REPO

TICK_S = 0.04


class FleetThread:
    """A stock-autopilot SimFleet running on its own thread and event loop."""

    def __init__(self, autopilot: str, **options) -> None:
        self.fleet = SimFleet(1, gcs=("127.0.0.1", 9), autopilot=autopilot, **options)
        self._ready = threading.Event()
        self._stop: asyncio.Event | None = None
        self._thread = threading.Thread(target=lambda: asyncio.run(self._run()), daemon=True)

    async def _run(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        async with self.fleet:
            self._ready.set()
            await self._stop.wait()

    def __enter__(self) -> "FleetThread":
        self._thread.start()
        assert self._ready.wait(10.0), "the simulated fleet did not start"
        return self

    def __exit__(self, *exc_info) -> None:
        self._loop.call_soon_threadsafe(self._stop.set)
        self._thread.join(10.0)

    @property
    def vehicle(self):
        return self.fleet.vehicles[0]

    @property
    def url(self) -> str:
        return f"udpout://127.0.0.1:{self.fleet.endpoints[0][1]}"


async def wait_for(predicate, timeout_s: float, every=None) -> None:
    async with asyncio.timeout(timeout_s):
        while not predicate():
            if every is not None:
                every()
            await asyncio.sleep(TICK_S)


@pytest.fixture
async def px4_agent():
    with FleetThread("px4") as sim:
        autopilot = MavsdkAutopilot(sim.url)
        try:
            await autopilot.start(timeout_s=20.0)
            yield sim, autopilot
        finally:
            await autopilot.close()


async def test_gnss_time_is_the_autopilots_within_5_ms_and_a_far_show_origin_refuses_arming(px4_agent):
    sim, autopilot = px4_agent
    vehicle = sim.vehicle
    for _ in range(5):
        await asyncio.sleep(0.3)
        truth = vehicle.gnss.gps_time(sim.fleet.world.clock.true_gps_s())
        assert abs(autopilot.gps_time_s() - truth) < 0.005
    lat, lon, alt = sim.fleet.origin
    autopilot.show_transform((lat, lon, alt), 0.0)
    assert autopilot.arming_refusal() is None
    autopilot.show_transform((lat + 0.1, lon, alt), 0.0)  # 11 km north
    assert "km from EKF origin" in autopilot.arming_refusal()


async def test_gnss_time_stays_within_5_ms_of_the_autopilots_when_mavsdk_hands_over_its_messages_late():
    rng = np.random.default_rng(7)
    with FleetThread("px4") as sim:
        autopilot = MavsdkAutopilot(sim.url)
        deliver = autopilot._on_clock_message

        def late(message, user) -> None:  # MAVSDK's callback thread behind by 0-0.5 s, 100 ms on average
            threading.Timer(min(0.5, rng.exponential(0.1)), deliver, (message, user)).start()

        autopilot._on_clock_message = late
        try:
            await autopilot.start(timeout_s=20.0)
            await wait_for(lambda: len(autopilot._clock.samples) >= 100, 30.0)  # SYSTEM_TIME 1 Hz, ATTITUDE 10 Hz
            for _ in range(5):
                truth = sim.vehicle.gnss.gps_time(sim.fleet.world.clock.true_gps_s())
                assert abs(autopilot.gps_time_s() - truth) < 0.005
                await asyncio.sleep(0.3)
        finally:
            await autopilot.close()


async def test_a_stalled_setpoint_loop_stops_offboard_so_the_px4_holds_instead_of_flying_a_stale_setpoint(px4_agent):
    sim, autopilot = px4_agent
    vehicle = sim.vehicle
    lat, lon, alt = sim.fleet.origin
    autopilot.show_transform((lat, lon, alt), 0.0)
    start = autopilot.position.copy()
    started_s = time.monotonic()

    def tick() -> None:  # climb at 1 m/s, as the core's tick would ask
        autopilot.loop_ticked()
        climb = min(3.0, time.monotonic() - started_s)
        autopilot.track(start + (0.0, 0.0, climb), np.array([0.0, 0.0, 1.0 if climb < 3.0 else 0.0]), np.zeros(3))

    flying = lambda: vehicle.mode.name == "OFFBOARD" and vehicle.position[2] > 1.0 and autopilot.activity == Activity.TRACKING  # noqa: E731
    await wait_for(flying, 15.0, every=tick)  # the agent sees it in the next HEARTBEAT and EXTENDED_SYS_STATE (1 Hz)
    stalled_at = sim.fleet.world.loop_time()
    time.sleep(1.0)  # the agent's event loop is stuck; MAVSDK keeps resending the last setpoint
    assert autopilot.held_by_watchdog
    await wait_for(lambda: vehicle.mode.name == "HOLD", 5.0)
    assert vehicle.setpoint.received_s < stalled_at + SETPOINT_STALL_S + 0.15  # the resending stopped
    tick()  # the loop is back: it does not fly on from the stale show
    await asyncio.sleep(0.5)
    assert vehicle.mode.name == "HOLD" and vehicle.setpoint.received_s < stalled_at + SETPOINT_STALL_S + 0.15


async def test_armed_for_the_start_the_setpoint_loop_streams_its_hold_every_tick_not_mavsdk_every_50_ms(px4_agent):
    sim, autopilot = px4_agent
    arrivals = sim.vehicle.setpoint_arrivals_unix_s

    def tick() -> None:  # the agent's tick in the last ARM_LEAD_S before the start
        autopilot.loop_ticked()
        autopilot.arm_for_start()

    await wait_for(lambda: sim.vehicle.armed and sim.vehicle.mode.name == "OFFBOARD", 10.0, every=tick)
    first = len(arrivals)
    await wait_for(lambda: len(arrivals) - first > 25, 5.0, every=tick)
    spacing_ms = 1000 * np.diff(arrivals[first:])
    assert abs(np.median(spacing_ms) - 1000 * TICK_S) < 5.0, spacing_ms  # MAVSDK's own copies alone would be 50 ms apart
    assert all(sim.vehicle.setpoint_repeats[first + 1 :])  # the same hold each time


def test_the_loops_wire_spacing_leaves_out_only_the_copies_that_end_a_stream():
    # a stream every 40 ms with one late tick (MAVSDK's copy at 50 ms, the tick 1 ms after it), then 5 copies of the last
    # setpoint every 50 ms after the agent stopped; 2 s later a second stream, ended the same way
    times_ms = [40.0 * k for k in range(30)] + [1210.0, 1211.0] + [1211.0 + 40 * k for k in range(1, 20)]
    repeats = [False] * 51
    repeats[30] = True  # the copy before the late tick
    times_ms += [times_ms[-1] + 50.0 * k for k in range(1, 6)]
    repeats += [True] * 5
    second = [4000.0 + 40.0 * k for k in range(20)] + [4760.0 + 50.0 * k for k in range(1, 6)]
    arrivals = np.array([times_ms + second]) / 1000.0
    flags = np.array([repeats + [False] * 20 + [True] * 5])
    every, loop = wire_spacing_ms(arrivals)[0], wire_spacing_ms(arrivals, flags)[0]
    assert every[2] == pytest.approx(50.0) and loop[2] == pytest.approx(50.0)  # the late tick's copy counts in both
    assert loop[4] == pytest.approx(100 / (50 + 19))  # one back to back among 50 + 19 spacings of the loop's,
    assert every[4] == pytest.approx(100 / (55 + 24))  # among 55 + 24 with the copies that end each stream


async def test_on_an_ardupilot_with_system_id_1_the_agents_own_id_feeds_its_gcs_failsafe_and_is_heard_under_sysid_enforce():
    from pymavlink import mavutil

    with FleetThread("ardupilot") as sim:
        vehicle = sim.vehicle
        assert vehicle.system_id == 1  # drone 1's autopilot: MAVSDK's own default system id as a companion computer
        clashing = MavsdkAutopilot(sim.url, own_system_id=1)
        try:
            with pytest.raises(RuntimeError, match="system id 1, the agent's own"):
                await clashing.start(timeout_s=20.0)
        finally:
            await clashing.close()
        autopilot = MavsdkAutopilot(sim.url)
        try:
            await autopilot.start(timeout_s=20.0)
            assert vehicle.gcs_seen_s is None  # SYSID_MYGCS is still 255: the agent's heartbeats do not count
            await autopilot.set_params({"SYSID_MYGCS": AGENT_SYSTEM_ID, "SYSID_ENFORCE": 1, "FS_GCS_ENABLE": 5})
            assert vehicle.params["SYSID_ENFORCE"] == 1
            await wait_for(lambda: vehicle.gcs_seen_s is not None, 5.0)  # the agent's heartbeats (1 Hz) now feed it
            station = mavutil.mavlink_connection(f"udpout:127.0.0.1:{sim.fleet.endpoints[0][1]}", source_system=255, source_component=190)
            try:  # a ground station at its usual id is not heard any more: its parameter write is dropped
                station.mav.param_set_send(1, 1, b"FS_GCS_TIMEOUT", 30.0, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
                await wait_for(lambda: vehicle.refused > 0, 5.0)
            finally:
                station.close()
            assert vehicle.params["FS_GCS_TIMEOUT"] == 5.0
            assert np.allclose(await autopilot.read_origin(), sim.fleet.origin, atol=1e-5)  # the agent's own requests are answered
        finally:
            await autopilot.close()


async def test_the_setpoint_loop_ticks_at_each_named_instant_and_its_25_hz_grid_moves_onto_it():
    with FleetThread("px4") as sim:
        agent = Agent(sim.url, ("127.0.0.1", 0), ("127.0.0.1", 9))
        try:
            await agent.start()
            endpoint, loop = agent.endpoint, asyncio.get_running_loop()
            ticks: list[tuple[float, float | None]] = []  # (loop time, the GPS time the tick was given)
            at_instant = lambda gps, instant: gps is not None and instant <= gps < instant + SETPOINT_PERIOD_S  # noqa: E731
            ticked_gps_s = [agent.autopilot.gps_time_s()]  # as the core: the GPS time of the last tick

            def tick(gps_time_s=None) -> None:
                ticks.append((loop.time(), gps_time_s))
                ticked_gps_s[0] = agent.autopilot.gps_time_s() if gps_time_s is None else gps_time_s

            endpoint.tick = tick
            named: list[float] = []
            endpoint.next_instant_gps_s = lambda: min((t for t in named if t > ticked_gps_s[0]), default=None)
            await wait_for(lambda: len(ticks) >= 3, 5.0)
            # an instant named well ahead (as a pause is, 1 s), between two ticks of the grid
            first = agent.autopilot.gps_time_s() + 0.5 + SETPOINT_PERIOD_S / 3
            at_loop_s = {first: loop.time() + first - agent.autopilot.gps_time_s()}
            named.append(first)
            await wait_for(lambda: any(at_instant(gps, first) for _, gps in ticks), 5.0)
            await wait_for(lambda: len(ticks) - next(i for i, (_, gps) in enumerate(ticks) if at_instant(gps, first)) > 20, 5.0)
            # one named just after a tick, nearer than the next one: the command wakes the sleeping loop
            second = agent.autopilot.gps_time_s() + SETPOINT_PERIOD_S / 4
            at_loop_s[second] = loop.time() + second - agent.autopilot.gps_time_s()
            named.append(second)
            endpoint.on_instant_named()
            await wait_for(lambda: any(at_instant(gps, second) for _, gps in ticks), 5.0)
            await wait_for(lambda: len(ticks) - next(i for i, (_, gps) in enumerate(ticks) if at_instant(gps, second)) > 20, 5.0)
        finally:
            await agent.close()
    times = np.array([t for t, _ in ticks])
    at_instant = lambda gps, instant: gps is not None and instant <= gps < instant + SETPOINT_PERIOD_S  # noqa: E731
    for instant in (first, second):
        k = next(i for i, (_, gps) in enumerate(ticks) if at_instant(gps, instant))
        # the grid goes on from the instant: the ticks after it fall whole periods after it (each woken a little late)
        periods = (times[k : k + 21] - at_loop_s[instant]) / SETPOINT_PERIOD_S
        assert abs(np.median(periods - np.round(periods))) < 0.1 and np.all(np.diff(np.round(periods)) >= 1), periods
    assert second > first and len([1 for _, gps in ticks if gps is not None]) == 2  # each instant ticked once


@pytest.mark.xdist_group("processes")
@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_a_5_drone_rehearsal_with_one_agent_per_stock_autopilot_lands_every_drone_on_its_plan(autopilot, tmp_path):
    show = tmp_path / "ring.yaml"
    show.write_text(ring_show_yaml("agents", 5))
    report_path = tmp_path / "r.json"
    run = subprocess.run(
        [sys.executable, "-m", "gcs.cli", "rehearse", str(show), "--agents", "--autopilot", autopilot, "--no-ui", "--no-stdin",
         "--report", str(report_path), "--log", str(tmp_path / "flight.jsonl")],
        cwd=REPO, capture_output=True, text=True, timeout=150,
    )  # fmt: skip
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    report = json.loads(report_path.read_text())
    assert report["landed"] == 5 and report["failures"] == []
    assert report["start_spread_ms"] <= 10.0
    assert report["max_deviation_m"] <= 0.5
    assert report["min_separation_m"] >= 2.3
    assert report["extra"]["autopilot"] == autopilot
    assert report["extra"]["agent_cpu_fraction_max"] < 0.5
    assert 35.0 <= report["extra"]["setpoint_spacing_ms"]["p50"] <= 45.0  # every 40 ms, as each agent reported on exit


async def rehearse_ring(tmp_path: Path, agents: AgentOptions, hold_s: float = 8.0) -> tuple[dict, list[dict], dict]:
    """A 5-drone ring show on agents (in this process's station); (report, flight-log records, truth).
    The flight log keeps INFO lines (the agents' output, the station's pauses) only with the root logger at INFO."""
    logging.getLogger().setLevel(logging.INFO)
    show = tmp_path / "ring.yaml"
    show.write_text(ring_show_yaml("agents", 5, hold_s=hold_s, rtk_loss="hold"))
    plan = show_plan_from(show)
    log_path, truth_path = tmp_path / "flight.jsonl", tmp_path / "truth.npz"
    report = await rehearse(plan, assets_from_plan(plan), None, f"file:{BUNDLED_CAPTURE}", ui=False, stdin=False,
                            log_path=log_path, keep_truth=truth_path, agents=agents)  # fmt: skip
    records = [json.loads(line) for line in log_path.read_text().splitlines()]
    return report.__dict__, records, dict(np.load(truth_path))


def seconds_after(records: list[dict], t_unix: float, predicate) -> float | None:
    times = [r["t_unix"] - t_unix for r in records if r["t_unix"] >= t_unix and predicate(r)]
    return min(times, default=None)


@pytest.mark.slow
@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
async def test_an_agent_killed_mid_show_leaves_its_autopilot_to_land_by_its_loss_action_and_the_station_alerts_within_2_s(autopilot, tmp_path):
    report, records, truth = await rehearse_ring(tmp_path, AgentOptions(autopilot, AgentFaults(kill_after_s={2: 2.0})))
    killed_at = next(e["t_unix"] for e in report["extra"]["agent_events"] if e["what"] == "agent killed")
    alert_s = seconds_after(records, killed_at, lambda r: r["kind"] == "alert" and "/3 slot" in r["text"] and "LOST" in r["text"])
    assert alert_s is not None and alert_s < 2.0
    heights = truth["positions"][:, 2, 2] - truth["positions"][0, 2, 2]
    # it was flying the show, and landed on its own: PX4 by COM_OBL_RC_ACT = 4, ArduPilot by FS_GCS_ENABLE = 5
    assert heights.max() > 3.0 and heights[-1] < 0.3
    assert report["landed"] == 4


@pytest.mark.slow
@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
async def test_a_cut_autopilot_link_is_reported_and_the_station_pauses_the_show_then_every_drone_lands(autopilot, tmp_path):
    report, records, truth = await rehearse_ring(tmp_path, AgentOptions(autopilot, AgentFaults(cut_link={2: (2.0, 3.0)})))
    cut_at = next(e["t_unix"] for e in report["extra"]["agent_events"] if e["what"] == "link cut")
    reported_s = seconds_after(records, cut_at, lambda r: r["kind"] == "event" and "autopilot link lost" in r.get("text", ""))
    assert reported_s is not None and reported_s < 2.0
    assert seconds_after(records, cut_at, lambda r: r["kind"] == "alert" and "/3 slot" in r["text"] and "RTK not fixed" in r["text"]) is not None
    assert seconds_after(records, cut_at, lambda r: r["kind"] == "event" and "show pause at" in r.get("text", "")) is not None
    assert report["landed"] == 5
    assert report["min_separation_m"] >= 2.3
    changes = clock_changes(records)
    assert [verb for verb, _ in changes] == ["pause", "continue"]
    others = np.delete(truth["setpoint_arrivals_gps_s"], 2, axis=0)  # drone 2's setpoints do not reach its autopilot
    # on every other drone the first setpoint on the changed clock arrives within one period of the instant: its agent
    # ticks at the instant, so what is left is its wake-up, MAVSDK and the socket (1-13 ms measured; a loop on its own
    # grid would add 0-40 ms to that). Not tighter: a stall of the whole shared machine (once, 32-36 ms on all four
    # drones alike) lands on every agent at once
    for verb, instant_gps_s in changes:
        delays_s = setpoint_delay_s(others, instant_gps_s)
        assert np.all(delays_s <= SETPOINT_PERIOD_S), (verb, delays_s)
