"""``droneshow fly SHOW.yaml|SHOWDIR --fleet FLEET.yaml [--station A --drones 1-250]``: fly a show on real drones.

SHOWDIR is a show planned ahead by ``droneshow plan-show`` (read back and checked against its show id).

The same workflow as ``droneshow rehearse``; the fleet file names the link endpoints, the
drones, the signing key, optionally an MQTT broker, and the firmware the drones run (``firmware: skybrush``:
``gcs.skybrush``). Bad show or fleet YAML stops here, before
anything is sent. Every flight writes a JSONL flight log (``--log``).

Several stations (``docs/stations.md``): ``--drones 1-250`` flies only those show slots (1-based);
with ``--station A`` (one of the fleet file's ``stations.names``) this station agrees on the show and
its GPS start time with the others through the fleet file's broker, and an abort reaches them all.
``--generate N`` re-plans the show's generated formations for N drones (as ``rehearse --drones N``).
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
from pathlib import Path

from fleet.mavlink.link import MavlinkLink
from fleet.mavlink.signing import load_key
from gcs.assets import assets_from_plan, show_plan_from
from gcs.console import setup_logging
from gcs.fleet_config import load_fleet_config
from gcs.landing import LandingShow
from gcs.operation import default_log_path, run_show
from gcs.skybrush import WORKFLOWS
from gcs.stations import (
    BrokerStartAgreement,
    StationAgreementError,
    StationConfigError,
    check_station,
    configured_in_share,
    share_for,
    share_of,
    show_digest,
)
from gcs.workflow import WorkflowOptions


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("show", type=Path, help="show YAML, or a SHOWDIR planned by droneshow plan-show")
    parser.add_argument("--fleet", type=Path, required=True, help="fleet YAML (see config/fleet.example.yaml)")
    parser.add_argument("--drones", metavar="A-B", help="fly only the show's slots A..B (1-based), e.g. 1-250")
    parser.add_argument("--station", help="this station's name in the fleet file's stations.names (several stations)")
    parser.add_argument("--generate", type=int, metavar="N", help="re-generate the show's generated formations for N drones")
    parser.add_argument("--signing-key", type=Path,
                        help="MAVLink 2 signing key file (droneshow keygen), overriding the fleet file's signing_key_file")
    parser.add_argument("--rtk", help="RTK source, overriding the fleet file's rtk_source")
    parser.add_argument("--exclude-failing", action="store_true", help="fly without drones failing preflight, if the show allows")
    parser.add_argument("--no-ui", action="store_true", help="plain log lines")
    parser.add_argument("--log", type=Path, help="flight log JSONL (default: logs/<show>-<time>.jsonl)")


def run(args: argparse.Namespace) -> int:
    fleet = load_fleet_config(args.fleet)  # before planning, so a bad fleet file is reported first
    if args.signing_key is not None:
        fleet = dataclasses.replace(fleet, signing_key=load_key(args.signing_key))
    check_station(args.station, fleet.stations, args.fleet)
    if args.generate is not None and not 1 <= args.generate <= 5000:
        raise StationConfigError(f"--generate: must be 1..5000, got {args.generate}")
    plan = show_plan_from(args.show, args.generate)
    n_slots = plan.positions.shape[1]
    share = share_for(args.station, args.drones, n_slots)
    configured = configured_in_share(fleet.drones, share)
    assets = assets_from_plan(share_of(plan, share) if share is not None else plan, fleet.firmware)
    agreement = None
    if args.station is not None:
        agreement = BrokerStartAgreement(fleet.mqtt, fleet.signing_key, assets.name, n_slots, args.station,
                                         fleet.stations, share, show_digest(plan), assets.policy.countdown_s,
                                         landing_show=LandingShow.of_plan(plan, share.first))
    setup_logging(ui=not args.no_ui)
    options = WorkflowOptions(
        expected_drones=fleet.expected_drones or len(assets.files),
        discover_timeout_s=fleet.discover_timeout_s,
        configured=configured,
        exclude_failing=args.exclude_failing,
    )

    log_path = args.log if args.log is not None else default_log_path(assets.name)

    async def fly():
        async with MavlinkLink(fleet.bind, fleet.broadcast, fleet.signing_key) as link:
            return await run_show(link, assets, options, not args.no_ui, args.rtk or fleet.rtk_source, log_path,
                                  mqtt=fleet.mqtt, mqtt_key=fleet.signing_key, agreement=agreement, share=share,
                                  workflow_type=WORKFLOWS[fleet.firmware])

    try:
        result = asyncio.run(fly())
    except StationAgreementError as exc:
        print(f"fly: NO-GO: {exc}")
        print(f"fly: flight log written to {log_path}")
        return 1
    print(f"fly: flight log written to {log_path}")
    for who, reason in result.failures.items():
        print(f"fly: {who}: {reason}")
    print(f"fly: {len(result.landed)}/{len(result.flying)} landed, go={result.go}, aborted={result.aborted}")
    return 0 if result.go and len(result.landed) == len(result.flying) and result.flying else 1

