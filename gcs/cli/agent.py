"""``droneshow agent``: fly droneshow's shows on the stock PX4 or ArduPilot autopilot this companion computer is wired to.

    droneshow agent --autopilot serial:///dev/ttyAMA0:921600 --listen 0.0.0.0:14555 --gcs HOST:14550

It prints ``agent: drone N (PX4) ready on HOST:PORT`` once the autopilot is connected and the
station can reach it, and stops on SIGINT/SIGTERM (the autopilot's own failsafes then act).
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import math
import os
import re
import signal
import sys
from pathlib import Path

from fleet.drone.mavsdk_autopilot import AGENT_SYSTEM_ID
from fleet.drone.realtime import REALTIME_PRIORITY, use_realtime_scheduling
from planner.errors import InputError

CLOSE_TIMEOUT_S = 3.0
DEFAULT_LISTEN = "127.0.0.1:14555"
DEFAULT_GCS = "127.0.0.1:14550"
AUTOPILOT_SCHEMES = ("serial://", "udp://", "udpin://", "udpout://", "tcp://", "tcpin://", "tcpout://")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--autopilot", required=True, help="MAVSDK connection to the autopilot, e.g. serial:///dev/ttyAMA0:921600 or udpout://127.0.0.1:14600")
    parser.add_argument("--listen", default=DEFAULT_LISTEN, help="HOST:PORT the station reaches this drone on (default %(default)s; port 0 = any)")
    parser.add_argument("--gcs", default=DEFAULT_GCS, help="ground station address HOST:PORT (default %(default)s)")
    parser.add_argument("--signing-key", type=Path, help="MAVLink 2 signing key file; unsigned commands are then ignored")
    parser.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                        help="write this autopilot parameter at start (repeatable; 4 is an integer, 4.0 a real), e.g. COM_OBL_RC_ACT=4")
    parser.add_argument("--system-id", default=str(AGENT_SYSTEM_ID),
                        help="this agent's MAVLink system id towards the autopilot, 1-255 and not the autopilot's own; ArduPilot's "
                             "SYSID_MYGCS must be set to it for its GCS failsafe to watch the agent (default %(default)s)")
    parser.add_argument("--realtime", action="store_true",
                        help=f"run under real-time scheduling (SCHED_FIFO {REALTIME_PRIORITY}), so that the setpoints leave on time on a "
                             "busy computer; needs CAP_SYS_NICE or an rtprio limit, else it says so in one line and runs on")
    parser.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"))


def parse_address(option: str, text: str, allow_port_zero: bool = False) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    low = 0 if allow_port_zero else 1
    if not sep or not host or not port.isdigit() or not low <= int(port) < 65536:
        raise InputError(f"{option}: {text!r} is not HOST:PORT")
    return host, int(port)


def parse_params(texts: list[str]) -> dict[str, int | float]:
    """``NAME=VALUE`` texts as a dict: VALUE an integer (``4``) or a real (``4.0``, ``1e-3``)."""
    params: dict[str, int | float] = {}
    for text in texts:
        name, sep, value = text.partition("=")
        if not sep or not re.fullmatch(r"[A-Za-z0-9_]{1,16}", name):
            raise InputError(f"--param: {text!r} is not NAME=VALUE with a parameter name of at most 16 characters")
        try:
            params[name] = int(value) if re.fullmatch(r"[+-]?\d+", value) else float(value)
        except ValueError:
            raise InputError(f"--param: {name}: {value!r} is not a number") from None
        if not math.isfinite(params[name]):
            raise InputError(f"--param: {name}: {value!r} is not a finite number")
    return params


def run(args: argparse.Namespace) -> int:
    if not args.autopilot.startswith(AUTOPILOT_SCHEMES):
        raise InputError(f"--autopilot: {args.autopilot!r} is not a MAVSDK connection URL ({', '.join(AUTOPILOT_SCHEMES)}...)")
    listen = parse_address("--listen", args.listen, allow_port_zero=True)
    gcs = parse_address("--gcs", args.gcs)
    params = parse_params(args.param)
    if not args.system_id.isdigit() or not 1 <= int(args.system_id) <= 255:
        raise InputError(f"--system-id: {args.system_id!r} is not a MAVLink system id (1-255)")
    key = None
    if args.signing_key is not None:
        from fleet.mavlink.signing import load_key

        key = load_key(args.signing_key)
    logging.basicConfig(level=args.log_level, stream=sys.stdout, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    if args.realtime:  # before MAVSDK starts its threads, which inherit it
        refused = use_realtime_scheduling()
        print(f"droneshow agent: {refused}" if refused else f"agent: real-time scheduling SCHED_FIFO {REALTIME_PRIORITY}",
              file=sys.stderr if refused else sys.stdout, flush=True)  # fmt: skip
    return asyncio.run(_serve(args.autopilot, listen, gcs, key, params, int(args.system_id)))


async def _serve(url: str, listen: tuple[str, int], gcs: tuple[str, int], key: bytes | None, params: dict, system_id: int) -> int:
    from fleet.drone.agent import Agent

    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    agent = Agent(url, listen, gcs, key, params, system_id)
    try:
        await agent.start()
    except ConnectionError as exc:
        await agent.close()
        raise InputError(f"--autopilot: {exc}") from None
    except (TimeoutError, RuntimeError) as exc:  # no autopilot answering, or a parameter refused
        await agent.close()
        print(f"droneshow agent: error: {exc}", file=sys.stderr, flush=True)
        return 1
    except OSError as exc:
        await agent.close()
        raise InputError(f"--listen: cannot bind {listen[0]}:{listen[1]}: {exc.strerror}") from None
    try:
        print(f"agent: drone {agent.endpoint.number} ({agent.autopilot.kind.name}) ready on {listen[0]}:{agent.port}", flush=True)
        await stop.wait()
    finally:
        print(agent.spacing_line(), flush=True)
        try:
            await asyncio.wait_for(agent.close(), CLOSE_TIMEOUT_S)
        except TimeoutError:
            print(f"agent: MAVSDK did not close within {CLOSE_TIMEOUT_S:.0f} s; exiting without it", flush=True)
            os._exit(0)  # its threads would keep the interpreter from exiting
    return 0
