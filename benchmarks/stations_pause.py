"""One pause and one landing for all stations: the operator's ``hold`` at station A of a two-station rehearsal,
mid-transition, and (``--land-at``) its ``land`` later on.

    nice -n 10 python benchmarks/stations_pause.py [--drones 500 | --showdir DIR] [--hold-at 9.0] [--pause-s 8]
                                                   [--land-at 30] [--baseline 5eaaff9 | --baseline none]
                                                   [--keep DIR]

Plans the demo show for N drones once, then flies it twice with ``droneshow rehearse SHOWDIR --stations 2``
(two simulated networks of N/2 drones, two ``droneshow fly`` stations, mosquitto): once with this
code's stations, once with the stations of ``--baseline`` (default: the last commit before the pause
was relayed between stations; a temporary ``git worktree`` of it), the simulators being this code's
in both. Station A's operator types ``hold`` so that the pause begins at show time ``--hold-at``
(the middle of the first transition by default) and ``continue`` ``--pause-s`` later. From the
simulators' merged ground truth it prints, per run: how many drones were in HOLD, the spread of their
first HOLD step (one 40 ms physics step is "in the same step"), the smallest distance between two
airborne drones while any was held and over the whole flight (and when, from the first HOLD), how
many landed, and the simulators' late steps (a starved simulator flies coarse steps, off its plan).
With ``--land-at T`` station A's operator also types ``land`` at show time T (after the continue): it
prints the smallest distance between airborne drones from that command to the ground, and how many
drones landed on their own takeoff spot (within 0.3 m). Compare with ``--baseline`` a commit whose
stations planned the landing of their own share only. ``--showdir`` flies a ``droneshow plan-show`` SHOWDIR
(with its stored landings: the pauses then rest on the landing grid, and the landing is the stored one)
instead of planning the demo; ``--baseline none`` flies this code only. ``--keep DIR`` keeps each run's
rehearsal output (``rehearse.log``), report and truth there.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from config import config_path  # noqa: E402
from fleet import gpstime  # noqa: E402
from fleet.stage import ShowStage  # noqa: E402
from gcs.flown import closest_pairs  # noqa: E402

BASELINE = "5eaaff9"
"""main before the pause was relayed between stations: each station paused only its own share."""
START = re.compile(r"^A \| .*GPS start time (?P<start>[\d.]+) s set and read back")
RUN_TIMEOUT_S = 1200.0
ON_SPOT_M = 0.3


async def rehearse(show_dir: Path, out: Path, hold_at_s: float, pause_s: float, baseline: Path | None,
                   land_at_s: float | None = None) -> dict:
    """One ``rehearse --stations 2`` of ``show_dir``; station A's operator holds so that the pause begins
    at show time ``hold_at_s`` (the station adds its 1 s lead), continues ``pause_s`` later and, with
    ``land_at_s``, lands the show at that show time (elapsed since the start, the pause included)."""
    command = [sys.executable, "-m", "gcs.cli", "rehearse", str(show_dir), "--stations", "2", "--no-ui",
               "--truth", str(out / "t.npz"), "--report", str(out / "r.json"), "--log", str(out / "flight.jsonl")]
    if baseline is not None:
        command += ["--stations-from", str(baseline)]
    process = await asyncio.create_subprocess_exec(*command, cwd=REPO, stdin=asyncio.subprocess.PIPE,
                                                   stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.STDOUT)
    lines: list[str] = []
    try:
        async with asyncio.timeout(RUN_TIMEOUT_S):
            start_gps_s = None
            while start_gps_s is None and (line := (await process.stdout.readline()).decode(errors="replace")):
                lines.append(line)
                if match := START.search(line):
                    start_gps_s = float(match["start"])
            reader = asyncio.create_task(_collect(process, lines))
            actions = [("hold", hold_at_s - 1.0), ("continue", hold_at_s - 1.0 + pause_s)]
            for verb, at_s in actions + ([("land", land_at_s)] if land_at_s is not None else []):
                if start_gps_s is None:
                    break  # the show did not start: the run is reported as it ended
                await _sleep_until_gps(start_gps_s + at_s)  # the operator's moment, on the drones' GPS clock
                with contextlib.suppress(ConnectionError):
                    process.stdin.write(f"{verb}\n".encode())
                    await process.stdin.drain()
            await process.wait()
            await reader
    finally:
        if process.returncode is None:
            process.kill()
            await process.wait()
    (out / "rehearse.log").write_text("".join(lines))
    if start_gps_s is None or process.returncode:
        print(f"rehearse exited {process.returncode}; its last lines ({out / 'rehearse.log'} has all):", flush=True)
        print("".join(lines[-12:]), end="", flush=True)
    report = json.loads((out / "r.json").read_text()) if (out / "r.json").exists() else {}
    truth = dict(np.load(out / "t.npz")) if (out / "t.npz").exists() else None
    return {"report": report, "truth": truth, "returncode": process.returncode, "started": start_gps_s is not None,
            "land_gps_s": start_gps_s + land_at_s if start_gps_s is not None and land_at_s is not None else None}


async def _collect(process: asyncio.subprocess.Process, lines: list[str]) -> None:
    while line := await process.stdout.readline():
        lines.append(line.decode(errors="replace"))


async def _sleep_until_gps(gps_s: float) -> None:
    await asyncio.sleep(max(0.0, gps_s - gpstime.unix_to_gps(time.time())))  # scheduling an operator action


def figures(run: dict, plan) -> dict:
    """The run's figures; NaN where the show did not fly."""
    truth = run["truth"]
    if truth is None or not run["started"]:
        return {"held": 0, "drones": run["report"].get("drones", 0), "spread_ms": float("nan"), "spread_steps": -1,
                "sep_paused_m": float("nan"), "sep_flight_m": float("nan"), "sep_flight_from_pause_s": float("nan"),
                "landed": run["report"].get("landed", 0),
                "exit": run["returncode"], "late_steps": run["report"].get("extra", {}).get("sim_late_steps", -1),
                "sep_landing_m": float("nan"), "on_spot": -1}
    stages, positions, times = truth["stages"], truth["positions"], truth["gps_time_s"]
    held = stages == ShowStage.HOLD
    holders = held.any(axis=0)
    first = np.argmax(held, axis=0)[holders]
    distances, _ = closest_pairs(positions)
    paused = held.any(axis=1)
    return {
        "held": int(holders.sum()),
        "drones": stages.shape[1],
        "spread_ms": 1000 * float(times[first.max()] - times[first.min()]) if first.size else float("nan"),
        "spread_steps": int(first.max() - first.min()) if first.size else -1,
        "sep_paused_m": float(distances[paused].min()) if paused.any() else float("nan"),
        "sep_flight_m": float(distances.min()),
        "sep_flight_from_pause_s": float(times[int(np.argmin(distances))] - times[first.min()]) if first.size else float("nan"),
        "landed": run["report"].get("landed", 0),
        "exit": run["returncode"],
        "late_steps": run["report"].get("extra", {}).get("sim_late_steps", -1),
        **landing_figures(run, plan),
    }


def landing_figures(run: dict, plan) -> dict:
    """From the ``land`` command to the end: the smallest distance between airborne drones, and how many
    drones ended within ON_SPOT_M of their own takeoff spot (``plan``: the planner.show.ShowPlan flown)."""
    if run.get("land_gps_s") is None:
        return {"sep_landing_m": float("nan"), "on_spot": -1}
    from gcs.flown import truth_by_slot

    truth = run["truth"]
    after = truth["gps_time_s"] >= run["land_gps_s"]
    distances, _ = closest_pairs(truth["positions"][after])
    final = truth_by_slot(truth, plan.takeoff, plan.heading_deg)[-1]
    on_spot = np.linalg.norm(final[:, :2] - plan.takeoff[:, :2], axis=1) < ON_SPOT_M
    return {"sep_landing_m": float(distances.min()), "on_spot": int(on_spot.sum())}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drones", type=int, default=500)
    parser.add_argument("--hold-at", type=float, help="show time (s) the pause begins (default: mid first transition)")
    parser.add_argument("--pause-s", type=float, default=8.0)
    parser.add_argument("--land-at", type=float, help="show time (s, elapsed since the start) station A lands the show")
    parser.add_argument("--baseline", default=BASELINE, help="the commit whose stations fly the comparison run (none: no comparison)")
    parser.add_argument("--showdir", type=Path, help="a plan-show SHOWDIR to fly (default: the demo planned for --drones)")
    parser.add_argument("--keep", type=Path, help="keep each run's output, report and truth in this directory")
    args = parser.parse_args()
    from gcs.assets import show_plan_from
    from planner.show import plan_show, save_show

    with tempfile.TemporaryDirectory(prefix="stations-pause-") as tmp:
        root = Path(tmp)
        runs_dir = args.keep or root
        runs_dir.mkdir(parents=True, exist_ok=True)
        began = time.perf_counter()
        if args.showdir is not None:
            plan, show_dir = show_plan_from(args.showdir), args.showdir
            args.drones = plan.positions.shape[1]
        else:
            plan, show_dir = plan_show(config_path("shows", "demo.yaml"), args.drones), root / "show"
            save_show(show_dir, plan)
        transition = next((a, b) for name, a, b in plan.phases if name.startswith("transition"))
        hold_at_s = args.hold_at if args.hold_at is not None else round(sum(transition) / 2, 2)
        print(f"demo, {args.drones} drones planned in {time.perf_counter() - began:.0f} s; pause at show time "
              f"{hold_at_s:.2f} s (first transition {transition[0]:.2f}-{transition[1]:.2f} s) for {args.pause_s:.0f} s", flush=True)
        runs = [("one show (this code)", None)]
        if args.baseline != "none":
            subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", str(root / "baseline"), args.baseline],
                           check=True, capture_output=True)
            runs.append((f"per station ({args.baseline})", root / "baseline"))
        try:
            rows = []
            for label, baseline in runs:
                out = runs_dir / label.split()[0]
                out.mkdir(exist_ok=True)
                run = asyncio.run(rehearse(show_dir, out, hold_at_s, args.pause_s, baseline, args.land_at))
                rows.append((label, figures(run, plan)))
                print(f"  {label}: done", flush=True)
        finally:
            with contextlib.suppress(subprocess.CalledProcessError):
                if len(runs) > 1:
                    subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(root / "baseline")],
                                   check=True, capture_output=True)
    print(f"{'stations code':<26} {'in HOLD':>9} {'first HOLD spread':>18} {'min sep paused':>15} {'min sep flight':>15} "
          f"{'(s from pause)':>14} {'landed':>7} {'exit':>4} {'sim late steps':>14} {'min sep landing':>15} {'on own spot':>11}")
    for label, f in rows:
        spread = f"{f['spread_ms']:.0f} ms / {f['spread_steps']} st" if f["spread_steps"] >= 0 else "-"
        print(f"{label:<26} {f['held']:>4}/{f['drones']:<4} {spread:>18} {f['sep_paused_m']:>13.2f} m "
              f"{f['sep_flight_m']:>13.2f} m {f['sep_flight_from_pause_s']:>+14.1f} {f['landed']:>7} {f['exit']:>4} "
              f"{f['late_steps']:>14} {f['sep_landing_m']:>13.2f} m {f['on_spot']:>11}")


if __name__ == "__main__":
    main()
