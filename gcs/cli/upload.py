"""``droneshow upload SHOWDIR --fleet FLEET.yaml``: upload and verify the show files only.

Crews use it to prepare drones ahead of the show: discover, map drones to slots, upload each
slot's file with a CRC32 check. Nothing is armed and no start time is set.
"""

from __future__ import annotations

import argparse
import asyncio
from pathlib import Path

from fleet import gpstime
from fleet.mavlink.link import MavlinkLink
from gcs.assets import assets_from_plan
from gcs.console import setup_logging, upload_progress
from gcs.fleet_config import FleetConfig, load_fleet_config
from gcs.operation import forwarding_rtk, show_frame_of
from gcs.workflow import ShowAssets, ShowWorkflow, WorkflowOptions
from planner.errors import InputError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("showdir", type=Path, help="a planned show directory (droneshow plan-show)")
    parser.add_argument("--fleet", type=Path, required=True, help="fleet YAML (see config/fleet.example.yaml)")
    parser.add_argument("--drones", type=int, help="drones to wait for (default: the fleet file's, else the show's)")
    parser.add_argument("--no-ui", action="store_true", help="plain log lines, for CI")


def run(args: argparse.Namespace) -> int:
    fleet = load_fleet_config(args.fleet)  # before anything else, so a bad fleet file is reported first
    from planner.show import load_show

    if not (args.showdir / "show.json").is_file():
        raise InputError(f"{args.showdir}: not a show directory (no show.json)")
    assets = assets_from_plan(load_show(args.showdir))
    setup_logging(ui=not args.no_ui)
    expected = args.drones or fleet.expected_drones or len(assets.files)
    failures = asyncio.run(upload(assets, fleet, expected, ui=not args.no_ui))
    for who, reason in failures.items():
        print(f"upload: {who}: {reason}")
    print(f"upload: {'all verified' if not failures else f'{len(failures)} failures'}")
    return 0 if not failures else 1


async def upload(assets: ShowAssets, fleet: FleetConfig, expected: int, ui: bool) -> dict[str, str]:
    """Discover, map and upload; returns a reason per drone or slot that is not verified."""
    async with MavlinkLink(fleet.bind, fleet.broadcast, fleet.signing_key) as link:
        options = WorkflowOptions(expected_drones=expected, discover_timeout_s=fleet.discover_timeout_s, configured=fleet.drones)
        async with forwarding_rtk(link, fleet.rtk_source):  # mapping by position needs RTK accuracy
            with upload_progress(sum(map(len, assets.files)), ui) as progress:
                workflow = ShowWorkflow(link, assets, options, show_frame_of(assets), gpstime.unix_to_gps, progress=progress)
                mapping = await workflow.discover()
                await workflow.upload(mapping)
        return workflow.result.failures
