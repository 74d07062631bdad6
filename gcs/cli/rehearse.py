"""``droneshow rehearse [SHOW.yaml]``: fly a show on a simulated fleet that this command starts.

The composition root of a rehearsal: plans the show (``planner.show``), starts
``droneshow sitl`` as a subprocess on loopback (on the other core), runs the same workflow as
``droneshow fly``, stops the simulator and measures the report from its ground-truth record.

With ``--signing-key FILE`` the simulated fleet starts keyless, as drones fresh from the bench: the
station provisions the key with SETUP_SIGNING (``gcs.provision``) and signs everything from then on.

``--stations K`` flies the show with K stations, K simulated networks and a mosquitto broker
(``gcs.cli.rehearse_stations``), in plain log lines.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import importlib.util
import logging
import os
import shutil
import signal
import sys
import tempfile
from pathlib import Path

import numpy as np

from config import config_path
from fleet.mavlink.link import MavlinkLink
from gcs.assets import assets_from_plan, show_plan_from
from gcs.console import setup_logging
from gcs.operation import default_log_path, run_show
from gcs.rehearse_agents import AgentOptions, AgentProcesses, free_port_block
from gcs.report import ShowReport, rehearsal_report
from gcs.skybrush import WORKFLOWS
from gcs.workflow import ShowAssets, WorkflowOptions, WorkflowResult
from planner.errors import InputError

log = logging.getLogger("droneshow.rehearse")

BUNDLED_CAPTURE = config_path("rtcm", "pygpsdata-MIXED-RTCM3.log")
"""A real receiver's RTCM3 epoch (7 frames, 1 kB), replayed in a loop so the simulated drones reach RTK fixed."""
CAPTURE_PERIOD_S = 2.5
"""Replay period of a capture file: within the simulated receiver's 5 s correction timeout, and sparing its CPU
(each GPS_RTCM_DATA costs a simulated drone a pure-Python CRC-24Q check)."""
SITL_READY_TIMEOUT_S = 120.0
MAX_STATIONS = 26
"""``--stations`` names its stations A to Z."""
SITL_STOP_TIMEOUT_S = 60.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("show", nargs="?", type=Path, help="show YAML or planned SHOWDIR (default: the embedded config/shows/demo.yaml)")
    parser.add_argument("--drones", type=int, help="re-generate the show's generated formations for N drones")
    parser.add_argument("--faults", type=Path, help="fault plan YAML for the simulated fleet")
    parser.add_argument("--report", type=Path, help="write the report JSON here")
    parser.add_argument("--no-ui", action="store_true", help="plain log lines, for CI")
    parser.add_argument("--rtk", help="RTK source (default: replay the bundled RTCM3 capture in a loop)")
    parser.add_argument("--exclude-failing", action="store_true", help="fly without drones failing preflight, if the show allows")
    parser.add_argument("--force", action="store_true", help="fly even on a no-go (to see what a faulty drone does)")
    parser.add_argument("--no-stdin", action="store_true", help="do not read operator commands from stdin")
    parser.add_argument("--truth", type=Path, help="keep the simulator's ground-truth record (npz) here")
    parser.add_argument("--rtk-types", help="forward only these RTCM3 message types, e.g. 1005,1230 (default: all)")
    parser.add_argument("--log", type=Path, help="flight log JSONL (default: logs/<show>-<time>.jsonl)")
    parser.add_argument("--signing-key", type=Path, help="provision this key (droneshow keygen) to the keyless fleet, then sign everything")
    parser.add_argument("--stations", type=int, metavar="K",
                        help="fly with K stations (droneshow fly --station), each on its own simulated network, and a "
                             "mosquitto broker; operator lines go to station A")
    parser.add_argument("--stations-from", type=Path, help=argparse.SUPPRESS)  # DIR: a checkout the stations run from (A/B runs)
    parser.add_argument("--agents", action="store_true", help="fly stock autopilots (--autopilot), each through its own droneshow agent process")
    parser.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4", help="with --agents: the simulated stock autopilot (default %(default)s)")
    parser.add_argument("--firmware", choices=("droneshow", "skybrush"), default="droneshow",
                        help="the show firmware the simulated drones run: droneshow's or Skybrush's (default %(default)s)")


def run(args: argparse.Namespace) -> int:
    show_path = args.show if args.show is not None else config_path("shows", "demo.yaml")
    if args.drones is not None and not 1 <= args.drones <= 5000:
        raise InputError(f"--drones: must be 1..5000, got {args.drones}")
    if args.agents and importlib.util.find_spec("sitl.stock") is None:
        raise InputError("--agents: this build has no stock-autopilot simulation (sitl.stock)")
    if args.agents and args.stations is not None and args.stations > 1:
        raise InputError("--agents: not with --stations (the agents report to one station)")
    if args.faults is not None:
        from sitl.faults import load_faults  # the composition root may know the simulator

        load_faults(args.faults)  # a bad fault file is refused here, before anything starts
    key = None
    if args.firmware == "skybrush" and (args.signing_key is not None or args.stations is not None or args.agents):
        option = ("--signing-key: provisioning a key (SETUP_SIGNING)" if args.signing_key is not None
                  else "--stations: several stations" if args.stations is not None else "--agents: the agent")  # fmt: skip
        raise InputError(f"{option} is droneshow's firmware's; not with --firmware skybrush")
    if args.signing_key is not None:
        from fleet.mavlink.signing import load_key

        key = load_key(args.signing_key)  # refuses a key that group or others may read
    rtk_source = args.rtk if args.rtk is not None else (f"file:{BUNDLED_CAPTURE}" if BUNDLED_CAPTURE.is_file() else None)
    rtk_types = _message_types(args.rtk_types)
    if args.stations is not None and not 1 <= args.stations <= MAX_STATIONS:
        raise InputError(f"--stations: must be 1..{MAX_STATIONS}, got {args.stations}")
    several = args.stations is not None and args.stations > 1
    if several:
        _check_stations_options(args)
    setup_logging(ui=not args.no_ui and not several)
    plan = show_plan_from(show_path, args.drones)
    log_path = args.log if args.log is not None else default_log_path(plan.name)
    if several:  # each station encodes its own share's show files
        from gcs.cli.rehearse_stations import rehearse_stations

        log.info("[plan] %s: %d drones, %.1f s", plan.name, plan.positions.shape[1], (plan.positions.shape[0] - 1) * plan.dt)
        report = asyncio.run(rehearse_stations(plan, args.stations, args.faults, rtk_source, stdin=not args.no_stdin,
                                               log_path=log_path, exclude_failing=args.exclude_failing, keep_truth=args.truth,
                                               station_checkout=args.stations_from))
    else:
        assets = assets_from_plan(plan, args.firmware)
        log.info("[plan] %s: %d drones, %.1f s", assets.name, len(assets.files), assets.duration_s)
        report = asyncio.run(rehearse(plan, assets, args.faults, rtk_source, ui=not args.no_ui, stdin=not args.no_stdin,
                                      log_path=log_path, exclude_failing=args.exclude_failing, force=args.force,
                                      keep_truth=args.truth, rtk_types=rtk_types, key=key,
                                      agents=AgentOptions(args.autopilot) if args.agents else None, firmware=args.firmware))
    print(report.summary())
    print(f"rehearse: flight log{'s' if several else ''} written to {log_path}"
          f"{' with -A, -B, ... before the suffix' if several else ''}")
    if args.report is not None:
        report.to_json(args.report)
        print(f"rehearse: report written to {args.report}")
    return 0 if report.landed == report.drones and not report.failures else 1


async def rehearse(
    plan, assets: ShowAssets, faults: Path | None, rtk_source: str | None, ui: bool, stdin: bool, log_path: Path,
    exclude_failing: bool = False, force: bool = False, keep_truth: Path | None = None, rtk_types: set[int] | None = None,
    key: bytes | None = None, agents: AgentOptions | None = None, firmware: str = "droneshow",
) -> ShowReport:
    """Start the simulator, fly ``assets`` on it (flight log at ``log_path``), stop it, and measure
    the report from its record. With ``key`` the keyless fleet is provisioned first, and the show flies signed.
    With ``agents`` the simulated drones are stock autopilots, each flown by its own agent process
    (``gcs.rehearse_agents``). ``firmware`` is what the simulated drones run (``assets`` must hold its show files)."""
    from planner.show import save_show

    with tempfile.TemporaryDirectory(prefix="droneshow-rehearse-") as tmp:
        show_dir, truth_path = Path(tmp) / "show", Path(tmp) / "truth.npz"
        save_show(show_dir, plan)
        async with MavlinkLink(bind=("127.0.0.1", 0), accept_unsigned=key is not None) as link:
            host, port = link.local_address
            command = [sys.executable, "-m", "gcs.cli", "sitl", "--show", str(show_dir), "--record", str(truth_path)]
            agent_processes = None
            if agents is None:
                command += ["--gcs", f"{host}:{port}", "--base-port", "0", "--firmware", firmware]
            else:  # the stock autopilots talk to their agents only
                base_port = free_port_block(len(assets.files))
                command += ["--gcs", "none", "--base-port", str(base_port), "--autopilot", agents.autopilot]
                ports = list(range(base_port, base_port + len(assets.files)))
                agent_processes = AgentProcesses(ports, (host, port), agents.faults, agents.params, agents.realtime)
            if faults is not None:
                command += ["--faults", str(faults)]
            sitl = await asyncio.create_subprocess_exec(
                *command, stdout=asyncio.subprocess.PIPE, stdin=asyncio.subprocess.DEVNULL, start_new_session=True
            )
            try:
                await wait_ready(sitl)
                if agent_processes is not None:
                    await agent_processes.start()
                provisioning = await _provision(link, len(assets.files), key) if key is not None else {}
                options = WorkflowOptions(expected_drones=len(assets.files), exclude_failing=exclude_failing, force=force)
                result = await run_show(link, assets, options, ui, rtk_source, log_path,
                                        stdin=stdin, rtk_file_period_s=CAPTURE_PERIOD_S, rtk_types=rtk_types,
                                        workflow_type=WORKFLOWS[firmware])
                rejected = dict(link.rejected)
            finally:
                if agent_processes is not None:
                    await agent_processes.close()
                await stop_sitl(sitl)
        truth = dict(np.load(truth_path))
        if keep_truth is not None:
            shutil.copyfile(truth_path, keep_truth)
    for drone, reason in provisioning.items():
        result.fail(drone, reason)
    report = _report(assets, result, truth, rejected)
    report.extra["signed"] = key is not None
    report.extra["firmware"] = firmware
    if agent_processes is not None:
        report.extra.update(autopilot=agents.autopilot, **agent_processes.figures())
    return report


async def _provision(link: MavlinkLink, n: int, key: bytes) -> dict:
    """Give the keyless simulated fleet ``key`` (SETUP_SIGNING, over this trusted setup link); from then on
    ``link`` signs everything and hears only signed frames. Returns a failure line per drone not provisioned."""
    from gcs.provision import provision_fleet

    drones = await link.wait_for_drones(n, timeout_s=SITL_READY_TIMEOUT_S)
    outcome = await provision_fleet(link, drones, key)
    link.accept_unsigned = False
    log.info("[provision] %d/%d drones provisioned with the signing key", len(outcome.provisioned), len(drones))
    return outcome.failures


def _check_stations_options(args: argparse.Namespace) -> None:
    """``--stations K``: the options it cannot take, and the broker it needs, checked before anything starts."""
    from gcs.broker import broker_class

    for option, value in (("--force", args.force), ("--signing-key", args.signing_key), ("--rtk-types", args.rtk_types)):
        if value:
            raise InputError(f"{option}: not with --stations (each station is a droneshow fly, which has no {option})")
    broker_class()


def _message_types(text: str | None) -> set[int] | None:
    if text is None:
        return None
    try:
        return {int(part) for part in text.split(",")}
    except ValueError:
        raise InputError(f"--rtk-types: expected comma-separated RTCM3 message numbers, got {text!r}") from None


async def wait_ready(sitl: asyncio.subprocess.Process) -> None:
    """Wait for the simulator's ``sitl: N drones ready`` line, then keep draining its output."""
    async with asyncio.timeout(SITL_READY_TIMEOUT_S):
        while True:
            line = await sitl.stdout.readline()
            if not line:
                raise RuntimeError(f"the simulator exited (code {await sitl.wait()}) before it was ready")
            text = line.decode(errors="replace").rstrip()
            log.info("[sitl] %s", text)
            if text.startswith("sitl:") and "ready" in text:
                break
    asyncio.create_task(_drain(sitl.stdout))


async def _drain(stream: asyncio.StreamReader) -> None:
    while line := await stream.readline():
        log.info("[sitl] %s", line.decode(errors="replace").rstrip())


async def stop_sitl(sitl: asyncio.subprocess.Process) -> None:
    """SIGINT lets the simulator write its record; kill it if it does not exit in time."""
    if sitl.returncode is not None:
        return
    with contextlib.suppress(ProcessLookupError):
        os.killpg(sitl.pid, signal.SIGINT)
    try:
        await asyncio.wait_for(sitl.wait(), SITL_STOP_TIMEOUT_S)
    except TimeoutError:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(sitl.pid, signal.SIGKILL)
        await sitl.wait()
        raise RuntimeError("the simulator did not stop within its timeout; no ground-truth record") from None


def _report(assets: ShowAssets, result: WorkflowResult, truth: dict, rejected: dict[str, int]) -> ShowReport:
    report = rehearsal_report(assets, result, truth)
    report.extra["link_rejected"] = rejected
    return report
