"""Skybrush export of the demo show: worst error as libskybrush plays the files, and sizes against droneshow's own.

    python benchmarks/skybrush_export.py [--drones 100,1000] [--showdir SHOWDIR ...]

For each fleet size the demo show is planned (not timed; ``--showdir`` takes shows planned before
by ``droneshow plan-show`` instead), then written both ways in the same run:
``droneshow export``'s .skyb files and .skyc (gcs.cli.export.export_skyb) and droneshow's own show
files (gcs.assets.assets_from_plan, the baseline), timed by the wall clock and in CPU seconds
(this process and its workers, which the machine's load does not inflate). libskybrush (tests/skybrush's peer, built with
cmake) plays every .skyb at every 25 Hz sample; the table gives the worst distance from the plan,
the worst colour step, the worst distance of the .skyc read back by ``droneshow import``, and the
sizes. Without cmake or the libskybrush source the .skyb column falls back to droneshow's own
reader and says so.
"""

from __future__ import annotations

import argparse
import resource
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tests" / "skybrush"))

from config import config_path  # noqa: E402
from fleet.skybrush import convert, skyb, skyc  # noqa: E402
from gcs.assets import assets_from_plan  # noqa: E402
from gcs.cli.export import export_skyb  # noqa: E402
from planner.show import load_show, plan_show  # noqa: E402
from skybrushkit import build_sampler, libskybrush_source, sample_with_libskybrush  # noqa: E402


def _peer():
    source = libskybrush_source()
    if source is None or shutil.which("cmake") is None:
        return None
    try:
        return build_sampler(source)
    except (RuntimeError, OSError):
        return None


def _played(files: list[Path], plan, sampler) -> tuple[np.ndarray, np.ndarray]:
    """positions (steps, n, 3) in droneshow's frame and colours (steps, n, 3) as the reader plays the files."""
    steps = plan.positions.shape[0]
    if sampler is not None:
        positions, colors, _ = sample_with_libskybrush(sampler, files, plan.dt, steps)
        return convert.from_skybrush(positions), colors
    show = convert.from_skyb_files([(f.name, f.read_bytes()) for f in files], "bench")
    positions, colors = show.sample(plan.dt)
    return positions[:steps], colors[:steps].astype(np.int64)


def _cpu_s() -> float:
    """CPU seconds of this process and its finished children (the export's pool): load does not inflate it."""
    return sum(getattr(resource.getrusage(who), f) for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN) for f in ("ru_utime", "ru_stime"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drones", default="100,1000")
    parser.add_argument("--showdir", nargs="+", type=Path, help="planned SHOWDIRs to use instead of planning the demo")
    args = parser.parse_args()
    sampler = _peer()
    reader = "libskybrush" if sampler is not None else "droneshow (libskybrush not built)"
    print(f".skyb played by {reader}; every 25 Hz sample of every drone")
    print(f"{'drones':>6} {'steps':>6} {'.skyb kB':>9} {'.skyc kB':>9} {'own kB':>8} {'export s (cpu)':>15} {'own s (cpu)':>12} "
          f"{'worst .skyb m':>14} {'colour':>6} {'worst .skyc m':>14} {'mm/unit':>8}")  # fmt: skip
    plans = (load_show(d) for d in args.showdir) if args.showdir else (
        plan_show(config_path("shows", "demo.yaml"), int(n)) for n in args.drones.split(","))
    for plan in plans:
        n = plan.positions.shape[1]
        with tempfile.TemporaryDirectory() as tmp:
            began, cpu = time.perf_counter(), _cpu_s()
            written = export_skyb(plan, Path(tmp))
            export_s, export_cpu = time.perf_counter() - began, _cpu_s() - cpu
            began, cpu = time.perf_counter(), _cpu_s()
            own = assets_from_plan(plan).files
            own_s, own_cpu = time.perf_counter() - began, _cpu_s() - cpu
            files = [p for p in written if p.suffix == ".skyb"]
            positions, colors = _played(files, plan, sampler)
            worst_skyb = float(np.linalg.norm(positions - plan.positions, axis=2).max())
            worst_colour = int(np.abs(colors - plan.colors.astype(np.int64)).max())
            back = skyc.decode(written[-1].read_bytes(), "show.skyc")
            back_positions, _ = back.sample(plan.dt)
            worst_skyc = float(np.linalg.norm(back_positions[: plan.positions.shape[0]] - plan.positions, axis=2).max())
            skyb_kb = sum(p.stat().st_size for p in files) / 1000
            scales = sorted({p.read_bytes()[10 + skyb.BLOCK_HEADER.size] & 0x7F for p in files})
            skyc_kb = written[-1].stat().st_size / 1000
        own_kb = sum(len(f) for f in own) / 1000
        print(f"{n:6} {plan.positions.shape[0]:6} {skyb_kb:9.1f} {skyc_kb:9.1f} {own_kb:8.1f} {export_s:7.1f} ({export_cpu:5.1f}) {own_s:5.1f} ({own_cpu:4.1f}) "
              f"{worst_skyb:14.4f} {worst_colour:6} {worst_skyc:14.4f} {','.join(map(str, scales)):>8}", flush=True)  # fmt: skip
    print(f"contract: within 0.02 m and 1 colour step; fit tolerance {convert.TOLERANCE_M} m; mm/unit: the .skyb files' scales")


if __name__ == "__main__":
    main()
