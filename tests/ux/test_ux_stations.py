"""Several stations, one show: two ``droneshow fly`` processes, two simulated sub-fleets and one real
mosquitto; the start-time agreement and the shared abort on their own."""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import json
import logging
import os
import signal
import sys
from pathlib import Path

import aiomqtt
import numpy as np
import pytest
import yaml

from fleet.mavlink import params as P
from fleet.mavlink.signing import write_key
from fleet.stage import ShowStage
from gcs.flightlog import read_flight_log
from gcs.mqtt import BrokerConfig, sign_command
from gcs.operation import local_command
from gcs.stations import (
    BrokerStartAgreement,
    Proposal,
    SlotRange,
    StationAgreementError,
    StationConfigError,
    StationsConfig,
    share_of,
    show_digest,
)
from sitl.fleet import SimFleet

from ux_helpers import RTCM_CAPTURE, LocalBroker

from showkit import ring_show_yaml, station, workflow
from testkit import free_udp_port

REPO = Path(__file__).parents[2]
KEY = bytes(range(32))
COUNTDOWN_S = 5.0
USERS = {"station-a": "pw-a", "station-b": "pw-b", "operator": "pw-op"}
SHOW = ring_show_yaml("duo", 6, hold_s=20)


def station_fleet_file(directory: Path, name: str, port: int, broker: LocalBroker, sim: SimFleet | None = None,
                       stations: dict | None = None) -> Path:
    """Station ``name``'s fleet file; with ``sim``, its drones are pinned to their show slots by identity."""
    directory.mkdir(exist_ok=True)
    write_key(directory / "fleet.key", KEY, overwrite=True)
    user = f"station-{name.lower()}"
    fleet = {
        "bind": f"127.0.0.1:{port}", "signing_key_file": "fleet.key", "expected_drones": 3, "discover_timeout_s": 15,
        "rtk_source": f"file:{RTCM_CAPTURE}",
        "mqtt": {"host": "127.0.0.1", "port": broker.port, "username": user, "password": USERS[user]},
        "stations": stations or {"names": ["A", "B"], "agree_timeout_s": 30},
    }
    if sim is not None:
        fleet["drones"] = [{"slot": v.number, "endpoint": f"127.0.0.1:{v.port}", "sysid": v.system_id} for v in sim.vehicles]
    path = directory / "fleet.yaml"
    path.write_text(yaml.safe_dump(fleet))
    return path


async def start_fly(show: Path, fleet: Path, station: str, drones: str, log_path: Path,
                    stdin=asyncio.subprocess.DEVNULL) -> asyncio.subprocess.Process:
    return await asyncio.create_subprocess_exec(
        sys.executable, "-m", "gcs.cli", "fly", str(show), "--fleet", str(fleet), "--station", station, "--drones", drones,
        "--no-ui", "--log", str(log_path), cwd=REPO, stdin=stdin,
        stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.STDOUT,
    )


@pytest.mark.xdist_group("processes")
async def test_two_stations_fly_their_shares_from_one_start_and_a_local_abort_on_a_lands_both(tmp_path, broker):
    from planner.show import plan_show

    show = tmp_path / "duo.yaml"
    show.write_text(SHOW)
    plan = plan_show(show)
    ports = {"A": free_udp_port(), "B": free_udp_port()}
    shares = {"A": (0, 3), "B": (3, 6)}  # 0-based show slots [first, end)
    logs = {name: tmp_path / f"{name}.jsonl" for name in ports}
    async with contextlib.AsyncExitStack() as stack:
        sims = {name: await stack.enter_async_context(SimFleet(
            3, gcs=("127.0.0.1", ports[name]), takeoff=plan.takeoff[first:end], origin=plan.origin, signing_key=KEY,
            first_drone=first)) for name, (first, end) in shares.items()}
        # A maps its drones by position; B's fleet file pins each drone to its show slot (3, 4, 5)
        fleets = {"A": station_fleet_file(tmp_path / "A", "A", ports["A"], broker),
                  "B": station_fleet_file(tmp_path / "B", "B", ports["B"], broker, sims["B"])}
        stations = {name: await start_fly(show, fleets[name], name, f"{first + 1}-{end}", logs[name])
                    for name, (first, end) in shares.items()}
        try:
            every = [v for sim in sims.values() for v in sim.vehicles]
            await sims["A"].wait_until(lambda _: all(v.position[2] > 2.0 for v in every), timeout_s=70)
            before_abort = {name: sim.recorder.arrays() for name, sim in sims.items()}
            os.kill(stations["A"].pid, signal.SIGINT)  # station A's operator aborts (Ctrl-C asks for abort)
            await sims["A"].wait_until(lambda _: all(v.stage == ShowStage.LANDED for v in every), timeout_s=30)
            outputs = {name: (await asyncio.wait_for(p.communicate(), 40))[0].decode() for name, p in stations.items()}
        finally:
            for process in stations.values():
                if process.returncode is None:
                    process.kill()
                    await process.wait()
        starts = [v.params.start_time_gps_s() for v in every]
        t0 = [v.params[P.SHOW_T0_S] + v.params[P.SHOW_T0_MS] / 1000 for v in every]
        truth = {name: sim.recorder.arrays() for name, sim in sims.items()}
    for name, out in outputs.items():
        assert "aborted=True" in out, out[-3000:]
        assert "fly: 3/3 landed" in out, out[-3000:]
        assert "stations agree on GPS start" in out, out[-3000:]
    # one start time for the six drones of both stations, and they really started together
    assert len(set(starts)) == 1 and starts[0] is not None
    logging.getLogger("test.stations").warning("measured: 6 drones of 2 stations started within %.1f ms of each other, "
                                               "%.1f ms of the agreed start at most", 1e3 * (max(t0) - min(t0)),
                                               1e3 * max(abs(t - starts[0]) for t in t0))
    assert max(t0) - min(t0) < 0.05
    assert all(abs(t - starts[0]) < 0.05 for t in t0)
    # each sub-fleet flew its own share of the show: the planned positions of its slots
    for name, (first, end) in shares.items():
        last_t = before_abort[name]["gps_time_s"][-1] - starts[0]
        planned = plan.positions[round(last_t / plan.dt), first:end]
        assert np.max(np.linalg.norm(before_abort[name]["positions"][-1] - planned, axis=1)) < 1.0
        record = truth[name]
        show_t = record["gps_time_s"] - starts[0]
        landed_at = show_t[np.argmax(np.all(record["stages"] == ShowStage.LANDED, axis=1))]
        assert landed_at < plan.duration_s - 10.0  # brought down by the abort, long before the plan's landing
    commands = {name: [(r["command"], r["source"]) for r in read_flight_log(path).records if r["kind"] == "command"]
                for name, path in logs.items()}
    assert commands["B"] == [("abort", "mqtt")]  # station B acted on A's abort, once
    from gcs.cli.replay import log_report

    replayed = log_report(read_flight_log(logs["B"]))  # B's log says whose share it is and rebuilds its outcome
    assert replayed.extra["station"] == "station B, slots 4-6" and replayed.landed == replayed.drones == 3
    assert "ABORT by operator" in outputs["B"] and "ABORT by operator" in outputs["A"]


async def test_a_station_that_cannot_agree_aborts_every_station_when_the_show_allows_no_exclusion(tmp_path, broker):
    from planner.show import plan_show

    show = tmp_path / "duo.yaml"
    show.write_text(SHOW)  # allow_exclude: false
    plan = plan_show(show)
    ports = {"A": free_udp_port(), "B": free_udp_port()}
    shares = {"A": (0, 3), "B": (3, 6)}
    # a misconfiguration: A waits for a station C that B's fleet file does not list, and nobody runs it.
    # A gives up 8 s after proposing, when B (5 s countdown) is already flying.
    fleets = {"A": station_fleet_file(tmp_path / "A", "A", ports["A"], broker,
                                      stations={"names": ["A", "B", "C"], "agree_timeout_s": 8}),
              "B": station_fleet_file(tmp_path / "B", "B", ports["B"], broker)}
    async with contextlib.AsyncExitStack() as stack:
        sims = {name: await stack.enter_async_context(SimFleet(
            3, gcs=("127.0.0.1", ports[name]), takeoff=plan.takeoff[first:end], origin=plan.origin, signing_key=KEY,
            first_drone=first)) for name, (first, end) in shares.items()}
        stations = {name: await start_fly(show, fleets[name], name, f"{first + 1}-{end}", tmp_path / f"{name}.jsonl")
                    for name, (first, end) in shares.items()}
        try:
            outputs = {name: (await asyncio.wait_for(p.communicate(), 60))[0].decode() for name, p in stations.items()}
        finally:
            for process in stations.values():
                if process.returncode is None:
                    process.kill()
                    await process.wait()
        truth = {name: sim.recorder.arrays() for name, sim in sims.items()}
        start_b = sims["B"].vehicles[0].params.start_time_gps_s()
    assert stations["A"].returncode == 1 and "fly: NO-GO: stations: no round-1 start proposal from C" in outputs["A"]
    assert "aborting every station" in outputs["A"]
    assert truth["A"]["positions"][:, :, 2].max() < 0.5  # A's drones never left the ground
    assert "stations agree on GPS start" in outputs["B"]  # B had A's proposal and went on
    assert "ABORT by operator" in outputs["B"] and "aborted=True" in outputs["B"], outputs["B"][-3000:]
    landed = np.all(truth["B"]["stages"] == ShowStage.LANDED, axis=1)
    landed_at = truth["B"]["gps_time_s"][np.argmax(landed)] - start_b
    assert landed[-1] and landed_at < plan.duration_s - 10.0  # B's drones were brought down by A's abort


async def test_an_abort_during_the_countdown_keeps_the_fleet_on_the_ground():

    n = 2
    async with station(n) as (link, sim, assets):
        flow = workflow(link, assets, n)
        show = asyncio.create_task(flow.run())
        await sim.wait_until(lambda s: all(v.stage == ShowStage.WAITING for v in s.vehicles), timeout_s=40)
        flow.operator.put_nowait("abort")  # e.g. another station's abort, during the countdown
        async with asyncio.timeout(40):
            result = await show
        # the workflow is done; watch the drones until well past the start time it had set
        await sim.wait_until(lambda s: s.vehicles[0].gps_time_s > result.start_gps_s + 4.0, timeout_s=30)
        highest_m = sim.recorder.arrays()["positions"][:, :, 2].max()
    assert result.aborted
    assert highest_m < 0.5


# -- the pieces on their own ---------------------------------------------------------------------------


def test_slot_ranges_are_1_based_on_the_command_line_and_checked_against_the_show():
    share = SlotRange.parse("251-500", 500)
    assert (share.first, share.count, list(share.slots)[:2], str(share)) == (250, 250, [250, 251], "251-500")
    assert SlotRange.parse("7", 10).slots == range(6, 7)
    assert share.overlaps(SlotRange.parse("500", 500)) and not share.overlaps(SlotRange.parse("1-250", 500))
    for bad in ("0-3", "3-2", "1-11", "a-b", "1-", "-3", ""):
        with pytest.raises(StationConfigError, match=r"^--drones: "):
            SlotRange.parse(bad, 10)


@pytest.fixture(scope="module")
def duo_plan(tmp_path_factory):
    from planner.show import plan_show

    path = tmp_path_factory.mktemp("duo") / "duo.yaml"
    path.write_text(SHOW)
    return plan_show(path)


def test_a_share_is_the_shows_slots_and_the_digest_sees_every_slot(duo_plan):
    plan = duo_plan
    share = share_of(plan, SlotRange.parse("2-4", 6))
    assert np.array_equal(share.positions, plan.positions[:, 1:4]) and np.array_equal(share.takeoff, plan.takeoff[1:4])
    assert np.array_equal(share.colors, plan.colors[:, 1:4])
    digest = show_digest(plan)
    assert show_digest(dataclasses.replace(plan, positions=plan.positions.copy())) == digest
    moved = dataclasses.replace(plan, positions=plan.positions.copy())
    moved.positions[100, 5, 0] += 0.01  # the last slot 1 cm off at one instant
    assert show_digest(moved) != digest
    assert show_digest(dataclasses.replace(plan, show_id=plan.show_id + 1)) != digest


def test_a_proposal_is_signed_and_a_tampered_or_garbled_one_is_refused():
    mine = Proposal("A", 2, "abc123", SlotRange.parse("1-3", 6), 1_400_000_123.456)
    payload = mine.encode(KEY, "duo")
    assert Proposal.decode(payload, KEY, "duo", 6) == mine
    tampered = json.loads(payload)
    tampered["start_gps_s"] += 10.0
    for bad, why in ((json.dumps(tampered).encode(), "bad signature"), (payload, "bad signature"),
                     (b"\xff{", "malformed"), (b'{"station": "A"}', "malformed")):
        with pytest.raises(ValueError, match=why):
            Proposal.decode(bad, KEY if bad is not payload else b"\x02" * 32, "duo", 6)
    with pytest.raises(ValueError, match="bad signature"):
        Proposal.decode(payload, KEY, "other-show", 6)


def agreement(broker: LocalBroker, station: str, share: str, digest: str = "d1", timeout_s: float = 10.0, names=("A", "B")):
    user = f"station-{station.lower()}"
    return BrokerStartAgreement(BrokerConfig("127.0.0.1", broker.port, user, USERS[user]), KEY, "duo", 6, station,
                                StationsConfig(tuple(names), timeout_s), SlotRange.parse(share, 6), digest, COUNTDOWN_S)


async def test_stations_take_the_latest_proposal_round_after_round(broker):
    a, b = agreement(broker, "A", "1-3"), agreement(broker, "B", "4-6")
    first = {"A": 1_400_000_010.0, "B": 1_400_000_012.5}
    async with asyncio.timeout(30):
        async with aiomqtt.Client("127.0.0.1", broker.port, username="operator", password=USERS["operator"]) as noise:
            # garbage, and a well-signed proposal from a station the fleet files do not list, both retained
            await noise.publish("droneshow/duo/stations/X/start", b"\x00garbage", qos=1, retain=True)
            stranger = Proposal("Z", 1, "d1", SlotRange.parse("1-6", 6), 1_400_000_099.0).encode(KEY, "duo")
            await noise.publish("droneshow/duo/stations/Z/start", stranger, qos=1, retain=True)
        agreed = await asyncio.gather(a(first["A"]), b(first["B"]))
        assert agreed == [max(first.values())] * 2
        second = {"A": 1_400_000_031.25, "B": 1_400_000_030.0}  # a preflight outlasted the countdown: round 2
        b_late = asyncio.create_task(b(second["B"]))
        assert await a(second["A"]) == max(second.values())
        assert await b_late == max(second.values())
        # round 3 for A alone: B flies round 2's start, so A gives up when that start comes, not after 10 s
        started = asyncio.get_running_loop().time()
        third = max(second.values()) - 1.5 + COUNTDOWN_S  # proposed 1.5 s before round 2's start
        with pytest.raises(StationAgreementError, match="no round-3 start proposal from B within 1.5 s"):
            await a(third)
        assert asyncio.get_running_loop().time() - started < 4.0
    assert a.round == 3 and b.round == 2
    assert a.counters["proposals_refused"] >= 1 and a.counters["proposals_unknown_station"] >= 1  # survived, counted


async def test_another_show_or_an_overlapping_share_is_refused_and_a_silent_station_times_out(broker):
    async with asyncio.timeout(30):
        results = await asyncio.gather(agreement(broker, "A", "1-3", "d1")(1_400_000_000.0),
                                       agreement(broker, "B", "4-6", "d2")(1_400_000_000.0), return_exceptions=True)
        assert all(isinstance(r, StationAgreementError) and "flies another show" in str(r) for r in results)
        results = await asyncio.gather(agreement(broker, "A", "1-3")(1_400_000_100.0),
                                       agreement(broker, "B", "3-6")(1_400_000_100.0), return_exceptions=True)
        assert all(isinstance(r, StationAgreementError) and "overlap" in str(r) for r in results)
        # B withdraws its (retained, overlapping) proposal; A then waits for B in vain, bounded
        await agreement(broker, "B", "3-6").withdraw()
        with pytest.raises(StationAgreementError, match=r"no round-1 start proposal from B within 2.0 s"):
            await agreement(broker, "A", "1-3", timeout_s=2.0)(1_400_000_100.0)


async def test_a_leftover_proposal_of_an_earlier_run_is_not_taken_for_a_station(broker):
    with pytest.raises(StationAgreementError):  # B proposed, gave up and crashed: its proposal stays retained
        await agreement(broker, "B", "4-6", names=("B", "C"), timeout_s=1.0)(1_400_000_000.0)
    a = agreement(broker, "A", "1-3", timeout_s=2.0)
    with pytest.raises(StationAgreementError, match="from B"):
        await a(1_400_000_000.0 + 3600.0)  # an hour later, B's round-1 proposal is history
    assert a.counters["proposals_stale"] == 1


async def test_a_station_abort_reaches_the_other_not_twice_itself_and_an_operator_abort_reaches_both(broker):
    from gcs.station_view import OperatorActions, StationView
    from gcs.mqtt import MqttBridge
    from fleet.state import FleetState

    calls: dict[str, list[str]] = {"A": [], "B": []}
    arrived = asyncio.Event()

    def note(name: str):
        return lambda: (calls[name].append("abort"), arrived.set())

    bridges, stop = {}, asyncio.Event()
    for name in ("A", "B"):
        user = f"station-{name.lower()}"
        view = StationView(FleetState(), phase=lambda n=name: f"show at {n}", name="duo")
        bridges[name] = MqttBridge(view, OperatorActions(note(name), lambda: None, lambda: None),
                                   BrokerConfig("127.0.0.1", broker.port, user, USERS[user]), KEY, station=name)
    tasks = [asyncio.create_task(bridge.run(stop)) for bridge in bridges.values()]
    try:
        async with asyncio.timeout(15), aiomqtt.Client("127.0.0.1", broker.port, username="operator",
                                                       password=USERS["operator"]) as client:
            await client.subscribe("droneshow/duo/stations/+/phase")
            await asyncio.gather(*(bridge.connected.wait() for bridge in bridges.values()))
            bridges["A"].send_command("abort")
            await arrived.wait()
            while bridges["A"].counters["own_commands_echoed"] < 1:
                await asyncio.sleep(0.05)  # polling the counter, bounded by the timeout
            phases = {}
            async for message in client.messages:  # each station's own retained phase, side by side
                phases[message.topic.value] = json.loads(message.payload)["phase"]
                if len(phases) == 2:
                    break
            assert calls == {"A": [], "B": ["abort"]}
            await client.publish("droneshow/duo/cmd", sign_command(KEY, "duo", "abort"), qos=1)  # an MQTT operator's
            while len(calls["A"]) + len(calls["B"]) < 3:
                await asyncio.sleep(0.02)  # polling the calls, bounded by the timeout
    finally:
        stop.set()
        await asyncio.wait_for(asyncio.gather(*tasks), 10)
    assert phases == {"droneshow/duo/stations/A/phase": "show at A", "droneshow/duo/stations/B/phase": "show at B"}
    assert calls == {"A": ["abort"], "B": ["abort", "abort"]}  # the operator's abort reached both stations
    assert bridges["B"].counters["commands_accepted"] == 2 and bridges["A"].counters["commands_sent"] == 1


def test_the_dashboard_header_says_which_station_and_share_it_shows():
    from fleet.state import FleetState
    from gcs.dashboard import Dashboard
    from gcs.station_view import StationView
    from gcs.operation import station_label

    from ux_helpers import recording_console

    share = SlotRange.parse("251-500", 500)
    label = station_label(agreement_of("B", share), share)
    console = recording_console()
    console.print(Dashboard(StationView(FleetState(), name="duo", label=label)).render())
    assert "duo  station B, slots 251-500  phase idle" in console.export_text()
    assert station_label(None, share) == "slots 251-500" and station_label(None, None) == ""


def agreement_of(station: str, share: SlotRange) -> BrokerStartAgreement:
    return BrokerStartAgreement(BrokerConfig(), KEY, "duo", 500, station, StationsConfig(("A", "B")), share, "d", 5.0)


async def test_an_abort_sent_before_the_bridge_is_connected_goes_out_once_it_is(broker):
    from fleet.state import FleetState
    from gcs.station_view import OperatorActions, StationView
    from gcs.mqtt import MqttBridge

    fired = asyncio.Event()
    receiver = MqttBridge(StationView(FleetState(), name="duo"), OperatorActions(fired.set, lambda: None, lambda: None),
                          BrokerConfig("127.0.0.1", broker.port, "station-b", USERS["station-b"]), KEY, station="B")
    sender = MqttBridge(StationView(FleetState(), name="duo"), OperatorActions(lambda: None, lambda: None, lambda: None),
                        BrokerConfig("127.0.0.1", broker.port, "station-a", USERS["station-a"]), KEY, station="A")
    sender.send_command("abort")  # not connected yet: kept, and signed when it goes out
    assert not await sender.flush(0.2)
    stop = asyncio.Event()
    tasks = [asyncio.create_task(receiver.run(stop))]
    try:
        async with asyncio.timeout(15):
            await receiver.connected.wait()
            tasks.append(asyncio.create_task(sender.run(stop)))
            assert await sender.flush(10.0)
            await fired.wait()
    finally:
        stop.set()
        await asyncio.wait_for(asyncio.gather(*tasks), 10)
    assert receiver.counters["commands_accepted"] == 1 and sender.counters["commands_sent"] == 1


def test_operator_slots_are_show_slots_turned_into_the_shares_own():
    share = SlotRange.parse("4-6", 6)  # show slots 3..5
    assert local_command("land 4", share) == "land 1"
    assert local_command("land 1", share) is None
    assert local_command("land 4", None) == "land 4"
    assert local_command("abort", share) == "abort" and local_command("hold", share) == "hold"


def test_bad_station_settings_are_one_line_errors_with_exit_2(tmp_path, capsys):
    from gcs.cli import main
    from gcs.fleet_config import FleetConfigError, load_fleet_config

    show = tmp_path / "duo.yaml"
    show.write_text(SHOW)
    write_key(tmp_path / "fleet.key", KEY, overwrite=True)
    mqtt = {"host": "127.0.0.1", "port": 1883, "username": "station-a", "password": "pw-a"}

    def fleet(**sections) -> Path:
        path = tmp_path / "fleet.yaml"
        path.write_text(yaml.safe_dump({"bind": "127.0.0.1:0", "signing_key_file": "fleet.key", **sections}))
        return path

    good = load_fleet_config(fleet(mqtt=mqtt, stations={"names": ["A", "B"], "agree_timeout_s": 12}))
    assert good.stations == StationsConfig(("A", "B"), 12.0)
    with pytest.raises(FleetConfigError, match=r"fleet.yaml: stations: needs the mqtt: broker"):
        load_fleet_config(fleet(stations={"names": ["A"]}))
    for stations, key in (({"names": []}, "names"), ({"names": ["A", "A"]}, "names"), ({"names": ["A/B"]}, "names"),
                          ({"names": ["A"], "agree_timeout_s": 0}, "agree_timeout_s"), ({"names": ["A"], "who": 1}, "who")):
        with pytest.raises(StationConfigError, match=rf"fleet.yaml: stations.{key}"):
            load_fleet_config(fleet(mqtt=mqtt, stations=stations))

    path = fleet(mqtt=mqtt, stations={"names": ["A", "B"]})
    for args, message in (
        (["--station", "C", "--drones", "1-3"], "--station: 'C' is not in"),
        (["--station", "A"], "--station: needs --drones A-B"),
        (["--station", "A", "--drones", "4-7"], "--drones: '4-7' is outside the show's slots 1-6"),
        (["--drones", "two"], "--drones: expected a slot range like 1-250"),
    ):
        assert main(["fly", str(show), "--fleet", str(path), "--no-ui", *args]) == 2
        err = capsys.readouterr().err
        assert err.startswith("droneshow fly: error: ") and message in err and err.count("\n") == 1, err
    assert main(["fly", str(show), "--fleet", str(fleet()), "--station", "A", "--drones", "1-3"]) == 2
    assert "has no stations: section" in capsys.readouterr().err
    pinned = fleet(drones=[{"slot": 3, "endpoint": "127.0.0.1:15001", "sysid": 4}])  # show slot 3 is the 4th, not in 1-3
    assert main(["fly", str(show), "--fleet", str(pinned), "--drones", "1-3", "--no-ui"]) == 2
    assert "gives 127.0.0.1:15001/4 slot 3, outside this share (show slots 0..2, 0-based)" in capsys.readouterr().err


async def test_an_aborted_station_proposes_nothing_and_an_unreachable_broker_is_a_bounded_error(broker):
    from gcs.retry import Backoff

    a = agreement(broker, "A", "1-3")
    a.abort()  # e.g. its operator aborted during the upload
    with pytest.raises(StationAgreementError, match="aborted before its start"):
        await a(1_400_000_000.0)
    with pytest.raises(StationAgreementError, match="from A"):  # so B cannot start with it
        await agreement(broker, "B", "4-6", timeout_s=1.0)(1_400_000_000.0)

    broker.stop()
    gone = agreement(broker, "A", "1-3")
    gone.connect = Backoff(max_retries=2, base_timeout_s=0.1, factor=2.0, max_timeout_s=1.0)
    async with asyncio.timeout(20):
        with pytest.raises(StationAgreementError, match=r"unreachable \(3 attempts\)"):
            await gone(1_400_000_000.0)
    assert gone.counters["connection_failures"] == 3
