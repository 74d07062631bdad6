"""``droneshow sitl``: run a simulated fleet until interrupted (or for ``--duration`` seconds).

It prints ``sitl: N drones ready on 127.0.0.1 ports A-B`` once every drone listens, and on
SIGINT/SIGTERM writes the ground-truth record (``--record``) and exits 0. ``--shards K`` runs
the fleet as K processes (``sitl.shards``) that look like one fleet from the ground.
"""

from __future__ import annotations

import argparse
import asyncio
from pathlib import Path

import numpy as np

from planner.errors import InputError
from sitl.fleet import DEFAULT_GRID_SPACING_M, DEFAULT_ORIGIN, HOST, SimFleet, grid_takeoff
from sitl.physics import Airframe
from sitl.shards import parse_shard, serve_shards, shard_slice
from sitl.stop_signals import StopSignals

DEFAULT_BASE_PORT = 14600


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--drones", type=int, help="number of drones (default: the show's, else 10)")
    parser.add_argument("--gcs", default=f"{HOST}:14550",
                        help="ground station address HOST:PORT (default %(default)s); with --autopilot also 'none': "
                             "the drones stream only to the peers that talk to them (e.g. onboard agents)")
    parser.add_argument("--base-port", type=int, default=DEFAULT_BASE_PORT, help="drone k listens on BASE+k; 0 = ephemeral")
    parser.add_argument("--faults", type=Path, help="fault plan YAML (see config/faults.example.yaml)")
    parser.add_argument("--record", type=Path, help="write the ground truth (npz) here on exit")
    parser.add_argument("--show", type=Path, help="SHOWDIR: place the drones on its takeoff spots, at its origin")
    parser.add_argument("--signing-key", type=Path, help="MAVLink 2 signing key file; unsigned commands are ignored")
    parser.add_argument("--spacing", type=float, default=DEFAULT_GRID_SPACING_M, help="takeoff grid spacing (m) without --show")
    parser.add_argument("--gusts", type=float, default=0.0, metavar="MPS2", help="wind gust strength, 1-sigma m/s^2 (default calm)")
    parser.add_argument("--duration", type=float, help="stop after this many seconds")
    parser.add_argument("--autopilot", choices=("px4", "ardupilot"), help="behave on MAVLink as stock PX4 or ArduPilot Copter (default: droneshow's firmware)")
    parser.add_argument("--firmware", choices=("droneshow", "skybrush"), default="droneshow",
                        help="the show firmware the drones run: droneshow's, or Skybrush's on ArduPilot Copter (default %(default)s)")
    parser.add_argument("--shards", type=int, default=1, help="run the fleet as this many processes (default 1)")
    parser.add_argument("--shard", help=argparse.SUPPRESS)  # I/K: this process runs shard I of K


def parse_address(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise InputError(f"--gcs: {text!r} is not HOST:PORT")
    return host, int(port)


def fleet_from_args(args: argparse.Namespace) -> SimFleet:
    """A SimFleet configured from the command line; InputError naming the option on bad input."""
    from sitl.faults import load_faults

    if args.gcs == "none" and args.autopilot is None:
        raise InputError("--gcs none: only with --autopilot (droneshow's firmware streams to its ground station)")
    gcs = None if args.gcs == "none" else parse_address(args.gcs)
    faults = load_faults(args.faults) if args.faults else None
    key = None
    if args.signing_key:
        from fleet.mavlink.signing import load_key

        key = load_key(args.signing_key)
    if not 0 <= args.base_port < 65536:
        raise InputError(f"--base-port: {args.base_port} is outside 0..65535")
    takeoff, origin, heading = args.spacing, DEFAULT_ORIGIN, 0.0
    n = args.drones
    if args.show:
        from planner.show import load_show

        show = load_show(args.show)
        takeoff, origin, heading = show.takeoff, tuple(show.origin), float(show.heading_deg)
        if n is not None and n != len(takeoff):
            raise InputError(f"--drones: {n} differs from the {len(takeoff)} drones of {args.show}")
        n = len(takeoff)
    if args.firmware == "skybrush" and args.autopilot is not None:
        raise InputError("--autopilot: the Skybrush firmware runs on its own ArduPilot Copter model; drop --autopilot")
    if args.gusts < 0:
        raise InputError(f"--gusts: {args.gusts} must be >= 0")
    n = 10 if n is None else n
    if n < 1:
        raise InputError(f"--drones: {n} must be at least 1")
    if args.base_port and args.base_port + n > 65536:
        raise InputError(f"--base-port: {args.base_port} + {n} drones runs past port 65535")
    if np.isscalar(takeoff):
        takeoff = grid_takeoff(n, takeoff)
    drones = slice(0, n) if args.shard is None else shard_slice(n, *parse_shard(args.shard))
    return SimFleet(drones.stop - drones.start, gcs=gcs, base_port=args.base_port, takeoff=takeoff[drones],
                    origin=origin, heading_deg=heading, faults=faults, signing_key=key,
                    airframe=Airframe(gust_std_mps2=args.gusts), record=args.record is not None,
                    first_drone=drones.start, autopilot=args.autopilot, firmware=args.firmware)  # fmt: skip


async def serve(fleet: SimFleet, record: Path | None, duration_s: float | None) -> int:
    with StopSignals() as stop:
        try:
            await fleet.start()
        except OSError as exc:
            await fleet.close()
            raise InputError(f"--base-port: cannot bind the drones' ports: {exc.strerror}") from None
        try:
            ports = [port for _, port in fleet.endpoints]
            print(f"sitl: {fleet.n} drones ready on {HOST} ports {min(ports)}-{max(ports)}", flush=True)
            await stop.wait(duration_s)
        finally:
            await fleet.close()
    if record is not None:
        fleet.recorder.save(record)
        print(f"sitl: wrote {len(fleet.recorder)} truth samples to {record}", flush=True)
    return 0


def run(args: argparse.Namespace) -> int:
    if args.shards < 1:
        raise InputError(f"--shards: {args.shards} must be at least 1")
    fleet = fleet_from_args(args)  # validates every option, also for the shards
    if args.shards > fleet.n:
        raise InputError(f"--shards: {args.shards} shards for {fleet.n} drones leaves some empty")
    if args.shards == 1:
        return asyncio.run(serve(fleet, args.record, args.duration))
    return asyncio.run(serve_shards(_child_args(args), args.shards, args.record, args.duration))


def _child_args(args: argparse.Namespace) -> list[str]:
    """The options every shard runs with (the parent keeps --record, --duration and --shards)."""
    child = ["--gcs", args.gcs, "--base-port", str(args.base_port), "--spacing", str(args.spacing), "--gusts", str(args.gusts),
             "--firmware", args.firmware]
    for option, value in (("--drones", args.drones), ("--faults", args.faults), ("--show", args.show), ("--signing-key", args.signing_key), ("--autopilot", args.autopilot)):
        if value is not None:
            child += [option, str(value)]
    return child
