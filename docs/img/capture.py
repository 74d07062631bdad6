"""Make the README images from real output: a rehearsal on the simulated fleet seen by the dashboard,
and the preview of the same show.

    python docs/img/capture.py [--drones 64] [--at-show-s 23] [--log /tmp/capture.jsonl]
                               [--preview-show SHOWDIR --preview-at-s 28]

A small show is generated here (rise, spread, hold, come back, land; lights cycle), flown by
``ShowWorkflow`` over a real ``MavlinkLink`` against ``droneshow sitl`` (its own process) with a few faults
(one drone loses RTK, one drains its battery, one dies). The dashboard renders into a recording
rich console; the frame at ``--at-show-s`` is exported as SVG and converted to
``docs/img/dashboard.png`` with headless chromium. The run is also written as a flight log, so
``droneshow replay LOG`` plays it back. ``docs/img/preview.png`` is chromium's screenshot of the
plotly preview HTML of ``--preview-show`` (e.g. ``droneshow plan-show -o SHOWDIR``, the demo show),
or of the generated show without it.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
from pathlib import Path
from types import SimpleNamespace

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from fleet import gpstime  # noqa: E402
from fleet.mavlink.link import MavlinkLink  # noqa: E402
from gcs.assets import assets_from_plan  # noqa: E402
from gcs.dashboard import Dashboard  # noqa: E402
from gcs.station_view import EventTap, OperatorActions, StationView  # noqa: E402
from gcs.flightlog import FlightLog, FlightRecorder  # noqa: E402
from gcs.operation import show_frame_of  # noqa: E402
from gcs.rtk import RtkForwarder, file_source  # noqa: E402
from gcs.workflow import ShowWorkflow, WorkflowOptions  # noqa: E402
from planner.preview import PreviewSource, load_preview_source, write_preview_html  # noqa: E402
from sitl.fleet import DEFAULT_ORIGIN, grid_takeoff  # noqa: E402

HERE = Path(__file__).resolve().parent
RTCM = HERE.parents[1] / "tests" / "data" / "rtcm" / "pygpsdata-RTCM3.log"
DT = 0.04


def smootherstep(u: np.ndarray) -> np.ndarray:
    """0 → 1 with zero speed and acceleration at both ends."""
    u = np.clip(u, 0.0, 1.0)
    return u**3 * (10 - 15 * u + 6 * u * u)


def demo_show(n: int) -> SimpleNamespace:
    """A ShowPlan-shaped show: the grid rises to 8-14 m, spreads 1.6x, holds, comes back and lands."""
    ground = grid_takeoff(n, 3.0)
    centre = ground.mean(axis=0) * (1, 1, 0)
    lifted = ground + np.column_stack([np.zeros((n, 2)), 8.0 + 6.0 * (ground[:, 1] / max(ground[:, 1].max(), 1))])
    spread = centre + (lifted - centre) * (1.6, 1.6, 1.0)
    legs = [(1.0, ground, ground), (7.0, ground, lifted), (6.0, lifted, spread), (5.0, spread, spread),
            (6.0, spread, lifted), (7.0, lifted, ground), (1.0, ground, ground)]
    positions = np.concatenate([
        a + (b - a) * smootherstep(np.arange(round(seconds / DT)) / (seconds / DT))[:, None, None]
        for seconds, a, b in legs
    ] + [ground[None]])
    t = np.arange(len(positions)) * DT
    hue = (t[:, None] / 12.0 + np.arange(n)[None, :] / n) % 1.0
    colors = (255 * np.stack([0.5 + 0.5 * np.cos(2 * math.pi * (hue - k / 3)) for k in range(3)], axis=2)).astype(np.uint8)
    colors[positions[:, :, 2] < 0.3] = (40, 40, 40)  # lights dim on the ground
    return SimpleNamespace(name="capture", show_id=7, dt=DT, positions=positions, colors=colors, takeoff=ground,
                           origin=DEFAULT_ORIGIN, heading_deg=0.0,
                           policy={"countdown_s": 8.0, "rtk_required": True, "rtk_loss": "continue"})


FAULTS = """
drones:
  3: {rtk_outages: [{start_s: 24.0, duration_s: 300.0}]}
  11: {battery_drain_pct_per_min: 150.0}
  19: {die_at_s: 30.0}
"""


async def start_sitl(n: int, gcs: tuple[str, int], faults: Path) -> asyncio.subprocess.Process:
    """``droneshow sitl`` in its own process (as ``rehearse`` does), on the default 3 m grid; waits until ready."""
    sitl = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "gcs.cli", "sitl", "--drones", str(n), "--base-port", "0", "--gcs", f"{gcs[0]}:{gcs[1]}",
        "--faults", str(faults), stdout=asyncio.subprocess.PIPE, stdin=asyncio.subprocess.DEVNULL,
    )
    async with asyncio.timeout(60):
        while not (line := (await sitl.stdout.readline()).decode()).startswith("sitl:") or "ready" not in line:
            if not line:
                raise RuntimeError("the simulator exited before it was ready")
    return sitl


async def main_async(args) -> tuple[Path, SimpleNamespace]:
    from rich.console import Console

    show = demo_show(args.drones)
    assets = assets_from_plan(show)
    tmp = Path(tempfile.mkdtemp())
    (tmp / "faults.yaml").write_text(FAULTS)
    console = Console(record=True, width=128, file=open(os.devnull, "w"), force_terminal=True, color_system="truecolor")
    svg = tmp / "dashboard.svg"
    async with MavlinkLink() as link:
        sitl = await start_sitl(args.drones, link.local_address, tmp / "faults.yaml")
        try:
            operator: asyncio.Queue[str] = asyncio.Queue()
            workflow = ShowWorkflow(link, assets, WorkflowOptions(expected_drones=args.drones, discover_timeout_s=20.0),
                                    show_frame_of(assets), gpstime.unix_to_gps, operator)
            view = StationView(link.fleet, phase=lambda: workflow.phase, start_gps_s=lambda: workflow.result.start_gps_s,
                               name=assets.name)
            logging.getLogger("droneshow").addHandler(EventTap(view))
            dashboard = Dashboard(view, OperatorActions.to_queue(operator), columns=32)
            stop = asyncio.Event()
            rtk = asyncio.create_task(RtkForwarder(link, file_source(RTCM, period_s=0.5)).run())
            with FlightLog(args.log, gps_now_s=view.fleet_gps_now_s, start_gps_s=view.start_gps_s) as flight_log:
                recorder = asyncio.create_task(FlightRecorder(
                    view, flight_log, {"origin": list(assets.origin), "heading_deg": assets.heading_deg,
                                       "drones": args.drones}, period_s=0.5, link=link).run(stop))
                live = asyncio.create_task(dashboard.run(stop, console=Console(file=open(os.devnull, "w")), keys=False))
                flight = asyncio.create_task(workflow.run())
                async with asyncio.timeout(240):
                    while not flight.done():
                        t = view.show_time_s()
                        if t is not None and t >= args.at_show_s and not svg.exists():
                            console.print(dashboard.render())
                            console.save_svg(str(svg), title="droneshow rehearse")
                        await asyncio.sleep(0.1)  # sampling the show clock for the screenshot moment
                result = flight.result()
                stop.set()
                for task in (recorder, live):
                    await asyncio.wait_for(task, 10)
            rtk.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await rtk
        finally:
            if sitl.returncode is None:
                sitl.send_signal(signal.SIGINT)
                try:
                    await asyncio.wait_for(sitl.wait(), 30)
                except TimeoutError:
                    sitl.kill()
    print(f"capture: {len(result.landed)}/{len(result.flying)} landed, {len(result.alerts)} alerts; log {args.log}")
    if not svg.exists():
        raise SystemExit("capture: the show never reached --at-show-s; no screenshot")
    return svg, show


def svg_size(path: Path) -> tuple[int, int]:
    """The pixel size in the viewBox of a rich-exported SVG."""
    view_box = re.search(r'viewBox="0 0 ([\d.]+) ([\d.]+)"', path.read_text()).groups()
    return tuple(math.ceil(float(v)) for v in view_box)


def chromium_png(source: Path, target: Path, width: int, height: int) -> None:
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    if browser is None:
        raise SystemExit("capture: chromium is not installed (apt-get install chromium)")
    subprocess.run([browser, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
                    f"--window-size={width},{height}", f"--screenshot={target}", "--virtual-time-budget=8000",
                    source.resolve().as_uri()], check=True, capture_output=True, timeout=120)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drones", type=int, default=64)
    parser.add_argument("--at-show-s", type=float, default=23.0)
    parser.add_argument("--log", type=Path, default=Path(tempfile.gettempdir()) / "droneshow-capture.jsonl")
    parser.add_argument("--preview-show", type=Path, help="SHOWDIR to preview (default: the generated show)")
    parser.add_argument("--preview-at-s", type=float, default=16.0, help="show time of the preview screenshot")
    parser.add_argument("--preview-only", action="store_true", help="skip the rehearsal and the dashboard image")
    args = parser.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    if not args.preview_only:
        svg, _ = asyncio.run(main_async(args))
        chromium_png(svg, HERE / "dashboard.png", *svg_size(svg))
    if args.preview_show is not None:
        source = load_preview_source(args.preview_show)
    else:
        show = demo_show(args.drones)
        source = PreviewSource(show.name, show.positions, show.colors, show.dt)
    html = Path(tempfile.mkdtemp()) / "preview.html"
    write_preview_html(source, html, max_frames=150, initial_s=args.preview_at_s)
    chromium_png(html, HERE / "preview.png", 1200, 800)
    print(f"capture: wrote {HERE / 'dashboard.png'} and {HERE / 'preview.png'}")


if __name__ == "__main__":
    main()
