"""``droneshow sitl --shards K``: one large fleet run as K processes (one asyncio loop each).

Shard i runs ``droneshow sitl ... --shard i/K`` with the drones of ``shard_slice``; ports,
system ids, takeoff spots and fault entries follow the show-wide drone number, so the fleet
looks the same from the ground. The parent prints one ready line for all of them, forwards
SIGINT/SIGTERM, and merges the shards' truth records into one.
"""

from __future__ import annotations

import asyncio
import math
import re
import signal
import sys
import tempfile
from pathlib import Path

import numpy as np

from planner.errors import InputError
from sitl.recorder import merge_records
from sitl.stop_signals import StopSignals

READY = re.compile(rb"sitl: (\d+) drones ready on (\S+) ports (\d+)-(\d+)")
READY_TIMEOUT_S = 60.0
STOP_TIMEOUT_S = 30.0


def shard_slice(n: int, shard: int, shards: int) -> slice:
    """The drones (0-based, contiguous) of ``shard`` out of ``shards`` for a fleet of ``n``."""
    size = math.ceil(n / shards)
    return slice(min(n, shard * size), min(n, (shard + 1) * size))


def parse_shard(text: str) -> tuple[int, int]:
    """``I/K`` -> (I, K); InputError naming --shard otherwise."""
    shard, sep, shards = text.partition("/")
    if not sep or not shard.isdigit() or not shards.isdigit() or not 0 <= int(shard) < int(shards):
        raise InputError(f"--shard: {text!r} is not I/K with 0 <= I < K")
    return int(shard), int(shards)


async def serve_shards(child_args: list[str], shards: int, record: Path | None, duration_s: float | None) -> int:
    """Run the shards until a signal (or ``duration_s``), then merge their records into ``record``."""
    loop = asyncio.get_running_loop()
    with StopSignals() as stop, tempfile.TemporaryDirectory(prefix="droneshow-shards-") as tmp:
        parts = [Path(tmp) / f"truth_{i}.npz" for i in range(shards)]
        children = []
        try:
            for i in range(shards):
                extra = ["--shard", f"{i}/{shards}"] + (["--record", str(parts[i])] if record else [])
                children.append(
                    await asyncio.create_subprocess_exec(
                        sys.executable, "-m", "gcs.cli", "sitl", *child_args, *extra, stdout=asyncio.subprocess.PIPE
                    )
                )
            drones, ports, host = 0, [], "127.0.0.1"
            for child in children:
                line = await asyncio.wait_for(child.stdout.readline(), READY_TIMEOUT_S)
                match = READY.match(line)
                if match is None:
                    raise InputError(f"--shards: a shard did not start ({line.decode(errors='replace').strip() or 'no output'})")
                drones += int(match.group(1))
                host = match.group(2).decode()
                ports += [int(match.group(3)), int(match.group(4))]
                loop.create_task(child.stdout.read())  # drain the rest so that the pipe never blocks
            print(f"sitl: {drones} drones ready on {host} ports {min(ports)}-{max(ports)} ({shards} shards)", flush=True)
            await stop.wait(duration_s)
        finally:
            for child in children:
                if child.returncode is None:
                    child.send_signal(signal.SIGINT)
            for child in children:
                try:
                    await asyncio.wait_for(child.wait(), STOP_TIMEOUT_S)
                except TimeoutError:
                    child.kill()
                    await child.wait()
        if record is not None:
            merged = merge_records([dict(np.load(part)) for part in parts])
            np.savez(record, **merged)
            print(f"sitl: wrote {len(merged['gps_time_s'])} truth samples of {drones} drones to {record}", flush=True)
    return 0
