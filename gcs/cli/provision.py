"""``droneshow provision --fleet FLEET.yaml``: give every drone the fleet file's signing key.

Run on the trusted setup link (the crew's bench), with the drones disarmed. The station listens
on the fleet file's ``bind`` address, hears keyless drones as well as keyed ones, waits for the
configured drones (or ``expected_drones``), sends each SETUP_SIGNING and confirms each by a reply
signed with the new key. ``--previous-key`` rotates drones that hold an older key.
Outgoing signing timestamps are reserved in ``--timestamp-file`` so they never go back.
"""

from __future__ import annotations

import argparse
import asyncio
import os
from pathlib import Path

from fleet.mavlink.link import MavlinkLink
from fleet.mavlink.signing import TimestampStore, load_key
from gcs.fleet_config import FleetConfig, load_fleet_config
from gcs.provision import ProvisionOutcome, provision_fleet
from planner.errors import InputError


def default_timestamp_file() -> Path:
    """``$XDG_STATE_HOME/droneshow/signing.timestamp`` (``~/.local/state`` by default)."""
    state = os.environ.get("XDG_STATE_HOME") or Path.home() / ".local" / "state"
    return Path(state) / "droneshow" / "signing.timestamp"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--fleet", type=Path, required=True, help="fleet YAML with signing_key_file (see config/fleet.example.yaml)")
    parser.add_argument("--drones", type=int, help="drones to wait for (default: the fleet file's)")
    parser.add_argument("--previous-key", type=Path, help="key file the drones hold now, when rotating keys")
    parser.add_argument("--timestamp-file", type=Path, help=f"signing timestamp reservation (default {default_timestamp_file()})")


def run(args: argparse.Namespace) -> int:
    fleet = load_fleet_config(args.fleet)
    if fleet.signing_key is None:
        raise InputError(f"{args.fleet}: signing_key_file: needed to provision drones")
    previous = load_key(args.previous_key) if args.previous_key else None
    expected = args.drones or fleet.expected_drones
    if expected is None:
        raise InputError(f"{args.fleet}: expected_drones: needed (or --drones N) when no drones are listed")
    stamp_path = args.timestamp_file or default_timestamp_file()
    stamp_path.parent.mkdir(parents=True, exist_ok=True)
    outcome = asyncio.run(provision(fleet, expected, previous, TimestampStore(stamp_path)))
    for drone, reason in outcome.failures.items():
        print(f"provision: {drone}: {reason}")
    print(f"provision: {len(outcome.provisioned)} drones hold the key, {len(outcome.failures)} failed")
    return 0 if outcome.ok else 1


async def provision(fleet: FleetConfig, expected: int, previous: bytes | None, timestamps: TimestampStore) -> ProvisionOutcome:
    """Discover the fleet on the setup link (unsigned drones too) and provision the fleet file's key."""
    async with MavlinkLink(fleet.bind, fleet.broadcast, previous or fleet.signing_key, accept_unsigned=True, timestamps=timestamps) as link:
        heard = await link.wait_for_drones(expected, timeout_s=fleet.discover_timeout_s)
        drones = list(fleet.drones) if fleet.drones else heard
        outcome = await provision_fleet(link, drones, fleet.signing_key)
        if fleet.drones:
            outcome.failures.update({drone: "not heard on the link" for drone in drones if drone not in heard and drone in outcome.failures})
        return outcome
