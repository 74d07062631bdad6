"""``droneshow reattach SHOW.yaml|SHOWDIR --fleet FLEET.yaml``: take over a fleet already flying a show.

After the station was killed or restarted mid-show: the same show and fleet file as ``droneshow fly``.
Given the show's SHOWDIR (``droneshow plan-show``) it listens at once; given the YAML it plans it again first.
Nothing is uploaded and nothing is armed: the drones are learnt from their telemetry, mapped to
slots (fleet file ids, else the show file each holds, else positions), their start time and show clock
(a pause in progress) are read back, and the show is monitored, with operator commands (``abort``,
``hold``, ``continue``, ``land N``, ``return``), until all are down.

Several stations: ``--station A --drones 1-250`` takes back station A's share only, and joins the
other stations again through the fleet file's broker (aborts, pauses and continues reach them all).
"""

from __future__ import annotations

import argparse
import asyncio
from pathlib import Path

from fleet.mavlink.link import MavlinkLink
from gcs.assets import assets_from_plan, show_plan_from
from gcs.console import setup_logging
from gcs.fleet_config import FleetConfigError, load_fleet_config
from gcs.landing import LandingShow
from gcs.operation import default_log_path, forwarding_rtk, run_show
from gcs.policy import ShowPolicy
from gcs.stations import BrokerStartAgreement, check_station, configured_in_share, share_for, share_of, show_digest
from gcs.workflow import WorkflowOptions


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("show", type=Path, help="the show YAML the fleet is flying, or its SHOWDIR (faster)")
    parser.add_argument("--fleet", type=Path, required=True, help="fleet YAML (see config/fleet.example.yaml)")
    parser.add_argument("--generate", type=int, metavar="N", help="the N the show was flown with (`fly --generate N`)")
    parser.add_argument("--drones", metavar="A-B", help="this station's share of the show's slots A..B (1-based), as flown")
    parser.add_argument("--station", help="this station's name in the fleet file's stations.names (several stations)")
    parser.add_argument("--rtk", help="RTK source, overriding the fleet file's rtk_source")
    parser.add_argument("--no-ui", action="store_true", help="plain log lines; operator commands from stdin")
    parser.add_argument("--log", type=Path, help="flight log JSONL (default: logs/<show>-<time>.jsonl)")


def run(args: argparse.Namespace) -> int:
    fleet = load_fleet_config(args.fleet)  # before planning, so a bad fleet file is reported first
    if fleet.firmware != "droneshow":
        raise FleetConfigError(f"{args.fleet}: firmware: reattach follows droneshow's firmware's show; not {fleet.firmware}")
    check_station(args.station, fleet.stations, args.fleet)
    # the same plan as the killed station's, so the same show files: a SHOWDIR is read back at once,
    # a show YAML is planned again first (seconds at hundreds of drones, while the show flies unmonitored)
    plan = show_plan_from(args.show, args.generate)
    policy = ShowPolicy.from_dict(plan.policy, f"show {plan.name!r}")  # all operator input checked before anything is sent
    n_slots = plan.positions.shape[1]
    share = share_for(args.station, args.drones, n_slots)
    configured = configured_in_share(fleet.drones, share)
    station = None
    if args.station is not None:  # this station of the show: its label, and the relay of aborts and pauses
        station = BrokerStartAgreement(fleet.mqtt, fleet.signing_key, plan.name, n_slots, args.station, fleet.stations,
                                       share, show_digest(plan), policy.countdown_s,
                                       landing_show=LandingShow.of_plan(plan, share.first))
    setup_logging(ui=not args.no_ui)
    rtk_source = args.rtk or fleet.rtk_source
    log_path = args.log if args.log is not None else default_log_path(plan.name)

    async def reattach():
        async with MavlinkLink(fleet.bind, fleet.broadcast, fleet.signing_key) as link:
            # the killed station's corrections stopped: resume them at once, before the drones' RTK fix times
            # out, while the show files are encoded (seconds at hundreds of drones) for their CRCs
            async with forwarding_rtk(link, rtk_source):
                assets = await asyncio.to_thread(assets_from_plan, share_of(plan, share) if share is not None else plan)
            options = WorkflowOptions(
                expected_drones=fleet.expected_drones or len(assets.files),
                discover_timeout_s=fleet.discover_timeout_s,
                configured=configured,
            )
            return await run_show(link, assets, options, not args.no_ui, rtk_source, log_path,
                                  mqtt=fleet.mqtt, mqtt_key=fleet.signing_key, resume=True, agreement=station, share=share)

    result = asyncio.run(reattach())
    print(f"reattach: flight log written to {log_path}")
    for who, reason in result.failures.items():
        print(f"reattach: {who}: {reason}")
    print(f"reattach: {len(result.landed)}/{len(result.flying)} landed, aborted={result.aborted}")
    return 0 if result.flying and len(result.landed) == len(result.flying) else 1
