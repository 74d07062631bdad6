"""``droneshow export SHOWDIR --format skyb -o DIR``: a planned show in Skybrush's formats.

Writes one ``drone_NNNN.skyb`` per drone (what Skybrush's firmware flies, in slot order) and
``show.skyc`` (the whole show, for Skybrush Live) into DIR.
"""

from __future__ import annotations

import argparse
import os
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from planner.errors import InputError

FORMATS = ("skyb",)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("showdir", type=Path, help="a planned show directory (droneshow plan-show or import)")
    parser.add_argument("--format", choices=FORMATS, default="skyb", help="skyb: a .skyb per drone and a .skyc (default)")
    parser.add_argument("-o", "--output", type=Path, required=True, help="directory to write (created if missing)")


def _drone_file(job: tuple[np.ndarray, np.ndarray, float]) -> bytes:
    from fleet.skybrush.convert import drone_skyb

    return drone_skyb(*job)


def export_skyb(plan, output: Path) -> list[Path]:
    """Write ``plan``'s (a ``planner.show.ShowPlan``) .skyb files and .skyc into ``output``."""
    from fleet.skybrush import skyc

    output.mkdir(parents=True, exist_ok=True)
    n = plan.positions.shape[1]
    jobs = [(plan.positions[:, k], plan.colors[:, k], plan.dt) for k in range(n)]
    try:
        with ProcessPoolExecutor(max_workers=min(n, os.cpu_count() or 1)) as pool:
            files = list(pool.map(_drone_file, jobs, chunksize=max(1, n // 16)))
        written = []
        for k, data in enumerate(files):
            path = output / f"drone_{k:04d}.skyb"
            path.write_bytes(data)
            written.append(path)
        path = output / "show.skyc"
        path.write_bytes(skyc.encode(plan.name, plan.positions, plan.colors, plan.dt, plan.origin, plan.heading_deg))
    except ValueError as exc:  # the show does not fit the format (range, segment length)
        raise InputError(f"{plan.name}: cannot be written as .skyb: {exc}") from None
    return written + [path]


def run(args: argparse.Namespace) -> int:
    from planner.show import load_show

    if not (args.showdir / "show.json").is_file():
        raise InputError(f"{args.showdir}: not a show directory (no show.json)")
    plan = load_show(args.showdir)
    began = time.perf_counter()
    written = export_skyb(plan, args.output)
    skyb_bytes = sum(p.stat().st_size for p in written if p.suffix == ".skyb")
    print(
        f"export: {len(written) - 1} .skyb files ({skyb_bytes / 1e3:.1f} kB) and {written[-1].name} "
        f"({written[-1].stat().st_size / 1e3:.1f} kB) in {args.output}, {time.perf_counter() - began:.1f} s"
    )
    return 0
