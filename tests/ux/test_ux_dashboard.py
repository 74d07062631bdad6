"""The dashboard: real telemetry from simulated drones over UDP, rendered by rich Live into a recording console."""

from __future__ import annotations

import asyncio
import logging
import time


from fleet.mavlink.link import MavlinkLink
from fleet.stage import ShowStage
from fleet.state import LINK_LOST_S, DroneId, FleetState
from gcs.dashboard import Dashboard, DashboardLimits, countdown_text, drone_condition
from gcs.station_view import EventTap, OperatorActions, StationView
from gcs.rtk import RtkForwarder, file_source
from sitl.faults import FaultPlan
from sitl.fleet import SimFleet
from sitl.gnss import FixType, GnssConfig

from ux_helpers import RTCM_CAPTURE, recording_console, wait_for_output

FAST_RTK = GnssConfig(float_after_s=0.2, fixed_after_s=0.4, silence_s=1.0)
OUTAGE_AT_S = 5.0


async def test_a_drone_losing_rtk_shows_within_2_s():
    faults = FaultPlan(drones={0: {"rtk_outages": [{"start_s": OUTAGE_AT_S, "duration_s": 100.0}]}})
    async with MavlinkLink() as link, SimFleet(3, gcs=link.local_address, gnss=FAST_RTK, faults=faults) as sim:
        assert len(await link.wait_for_drones(3, timeout_s=10.0)) == 3
        rtk_task = asyncio.create_task(RtkForwarder(link, file_source(RTCM_CAPTURE, period_s=0.2)).run())
        console = recording_console()
        stop = asyncio.Event()
        dashboard = Dashboard(StationView(link.fleet, phase=lambda: "show"), refresh_hz=4.0)
        live = asyncio.create_task(dashboard.run(stop, console=console, keys=False))
        first = DroneId("127.0.0.1", sim.endpoints[0][1], 1)
        try:
            await wait_for_output(console, lambda t: "3 drones" in t and "RTK not fixed" not in t, timeout_s=OUTAGE_AT_S)
            assert sim.vehicles[0].fix_type == FixType.RTK_FIXED, "the outage began before the dashboard saw RTK fixed"
            await sim.wait_until(lambda f: f.vehicles[0].fix_type != FixType.RTK_FIXED, timeout_s=OUTAGE_AT_S + 5.0)
            lost_at = time.monotonic()
            text = await wait_for_output(console, lambda t: f"RTK not fixed: {first}" in t, timeout_s=2.0)
            shown_after_s = time.monotonic() - lost_at
            assert shown_after_s < 2.0
            assert "RTK not fixed 1" in text  # counted, and only that drone
            assert all(v.fix_type == FixType.RTK_FIXED for v in sim.vehicles[1:])
        finally:
            stop.set()
            await asyncio.wait_for(live, 5.0)
            rtk_task.cancel()


def _fleet(n: int, now_s: float) -> FleetState:
    fleet = FleetState()
    for k in range(n):
        state = fleet.record(DroneId("127.0.0.1", 30000 + k, k + 1))
        state.last_seen_s, state.stage, state.fix_type, state.battery_pct = now_s, ShowStage.SHOW, 6, 90.0
    return fleet


def test_confirmation_flow_calls_abort_only_after_confirming():
    calls: list[str] = []
    actions = OperatorActions(abort=lambda: calls.append("abort"), land_all=lambda: calls.append("land"),
                              return_all=lambda: calls.append("return"))
    view = StationView(_fleet(2, time.monotonic()))
    commands: list[str] = []
    view.listeners.append(lambda e: commands.append((e.text, e.source)) if e.kind == "command" else None)
    dashboard = Dashboard(view, actions)
    console = recording_console()

    dashboard.press("a")
    assert calls == []
    console.print(dashboard.render())
    assert "Confirm ABORT" in console.export_text(clear=True)
    dashboard.press("n")  # any other key cancels
    assert calls == [] and dashboard.pending is None
    dashboard.press("a")
    dashboard.press("y")
    assert calls == ["abort"]
    assert commands == [("abort", "dashboard")]
    dashboard.press("y")  # a stray confirmation with nothing pending does nothing
    dashboard.press("l")
    dashboard.press("y")
    dashboard.press("r")
    dashboard.press("x")
    assert calls == ["abort", "land"]


def test_a_stale_confirmation_expires(monkeypatch):
    calls: list[str] = []
    actions = OperatorActions(abort=lambda: calls.append("abort"), land_all=lambda: None, return_all=lambda: None)
    dashboard = Dashboard(StationView(FleetState()), actions)
    clock = [1000.0]
    monkeypatch.setattr("gcs.dashboard.time.monotonic", lambda: clock[0])
    dashboard.press("a")
    clock[0] += Dashboard.CONFIRM_TIMEOUT_S + 0.1
    dashboard.press("y")
    assert calls == [] and dashboard.pending is None


async def test_awaitable_actions_run_as_tasks():
    operator: asyncio.Queue[str] = asyncio.Queue()
    done = asyncio.Event()

    async def abort() -> None:
        await operator.put("abort")
        done.set()

    dashboard = Dashboard(StationView(FleetState()), OperatorActions(abort, lambda: None, lambda: None))
    dashboard.press("a")
    dashboard.press("y")
    await asyncio.wait_for(done.wait(), 2.0)
    assert operator.get_nowait() == "abort"


def test_queue_actions_speak_the_workflow_operator_lines():
    operator: asyncio.Queue[str] = asyncio.Queue()
    actions = OperatorActions.to_queue(operator)
    for name in ("abort", "land", "return", "hold"):
        actions.invoke(name)
    actions.invoke("land slot", 17)
    assert [operator.get_nowait() for _ in range(5)] == ["abort", "land", "return", "hold", "land 17"]


def test_landing_one_slot_is_typed_then_confirmed_and_anything_else_cancels():
    operator: asyncio.Queue[str] = asyncio.Queue()
    view = StationView(_fleet(2, time.monotonic()))
    commands: list[tuple[str, str]] = []
    view.listeners.append(lambda e: commands.append((e.text, e.source)) if e.kind == "command" else None)
    dashboard = Dashboard(view, OperatorActions.to_queue(operator))
    console = recording_console()

    def screen() -> str:
        console.print(dashboard.render())
        return console.export_text(clear=True)

    for key in "s12":
        dashboard.press(key)
    assert "Land which show slot? 12_" in screen()
    dashboard.press("\x7f")  # Backspace
    dashboard.press("4")
    dashboard.press("\r")
    assert "Confirm LAND of slot 14?" in screen() and operator.empty()
    dashboard.press("y")
    assert operator.get_nowait() == "land 14" and commands == [("land 14", "dashboard")]
    assert "LAND 14 sent" in screen()
    for keys in ("s3x", "s\r", "s5\rn", "hn"):  # a letter, Enter with no digits, and a refused confirmation cancel
        for key in keys:
            dashboard.press(key)
        assert dashboard.pending is None and "cancelled" in screen()
    dashboard.press("h")
    dashboard.press("y")
    assert operator.get_nowait() == "hold" and operator.empty()
    assert "[s] land one slot" in screen()


def test_keys_for_actions_a_view_does_not_offer_only_say_so():
    calls: list[str] = []
    dashboard = Dashboard(StationView(FleetState()), OperatorActions(lambda: calls.append("abort"), lambda: None, lambda: None))
    for key in "s1\ryhy":
        dashboard.press(key)
    assert calls == [] and dashboard.pending is None
    assert "hold: not available" in dashboard.status.plain


def test_conditions_take_the_worst_first():
    now = 100.0
    limits = DashboardLimits()
    state = _fleet(1, now)[DroneId("127.0.0.1", 30000, 1)]
    assert drone_condition(state, now, 0.1, limits) is None
    state.battery_pct = limits.battery_low_pct - 1
    assert drone_condition(state, now, 0.1, limits) == "battery"
    state.fix_type = 3
    assert drone_condition(state, now, 0.1, limits) == "rtk"
    assert drone_condition(state, now, limits.bubble_m + 0.5, limits) == "deviation"
    state.stage = ShowStage.ERROR
    assert drone_condition(state, now, limits.bubble_m + 0.5, limits) == "error"
    assert drone_condition(state, now + LINK_LOST_S + 0.1, None, limits) == "link"


def test_countdown_and_alerts_from_the_monitor_log():
    start = 1_400_000_100.0
    gps = [start - 12.34]
    view = StationView(_fleet(3, time.monotonic()), start_gps_s=lambda: start, gps_now_s=lambda: gps[0])
    assert countdown_text(view.show_time_s()).plain == "T-00:12.3"
    gps[0] = start + 65.0
    assert countdown_text(view.show_time_s()).plain == "T+01:05.0"
    assert countdown_text(None).plain == "no GPS start time set"

    logger = logging.getLogger("droneshow.monitor.test")
    tap = EventTap(view)
    logger.addHandler(tap)
    try:
        logger.warning("ALERT %s", "drone 127.0.0.1:30001/2 slot 1: battery low at show time 65.0 s")
        logger.info("[show] a workflow line")
    finally:
        logger.removeHandler(tap)
    assert [a.text for a in view.alerts] == ["drone 127.0.0.1:30001/2 slot 1: battery low at show time 65.0 s"]
    console = recording_console()
    console.print(Dashboard(view).render())
    text = console.export_text()
    assert "T+01:05.0" in text and "battery low at show time 65.0 s" in text and "alerts (1)" in text


async def test_dashboard_keys_land_one_drone_then_hold_and_land_the_rest_of_a_flying_fleet():

    from showkit import station, workflow

    n = 3
    async with station(n) as (link, sim, assets):
        flow = workflow(link, assets, n)
        view = StationView(link.fleet, phase=lambda: flow.phase, start_gps_s=lambda: flow.result.start_gps_s)
        dashboard = Dashboard(view, OperatorActions.to_queue(flow.operator))
        console, stop = recording_console(), asyncio.Event()
        live = asyncio.create_task(dashboard.run(stop, console=console, keys=False))
        show = asyncio.create_task(flow.run())
        try:
            await sim.wait_until(lambda s: all(v.position[2] > 1.5 for v in s.vehicles), timeout_s=45)
            vehicle_of_slot = {slot: next(v for v in sim.vehicles if v.port == drone.port)
                               for drone, slot in flow.result.mapping.slots.items()}
            for key in "s1\r":
                dashboard.press(key)
            await wait_for_output(console, lambda t: "Confirm LAND of slot 1?" in t, timeout_s=2.0)
            dashboard.press("y")
            await sim.wait_until(lambda s: vehicle_of_slot[1].stage in (ShowStage.LANDING, ShowStage.LANDED), timeout_s=5)
            assert all(vehicle_of_slot[k].stage in (ShowStage.TAKEOFF, ShowStage.SHOW) for k in (0, 2))  # the others fly on
            dashboard.press("h")
            dashboard.press("y")
            await sim.wait_until(lambda s: all(vehicle_of_slot[k].stage == ShowStage.HOLD for k in (0, 2)), timeout_s=5)
            held_z = [vehicle_of_slot[k].position[2] for k in (0, 2)]
            dashboard.press("l")
            dashboard.press("y")
            async with asyncio.timeout(40):
                result = await show
        finally:
            stop.set()
            await asyncio.wait_for(live, 5.0)
    assert min(held_z) > 1.0  # held in the air until the operator landed them
    assert sorted(result.landed) == sorted(result.flying) and len(result.flying) == n
