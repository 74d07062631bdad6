"""``droneshow import SHOW.skyc|DIR -o SHOWDIR``: a show from Skybrush's formats as a droneshow SHOWDIR.

The source is a ``.skyc`` (Skybrush Studio's export) or a directory of ``.skyb`` files (one drone
each, in file-name order). The paths are sampled every ``dt_s`` of the planner configuration
(25 Hz) and verified against its limits; the SHOWDIR is written even when they are broken, so
that ``droneshow verify SHOWDIR`` can list every breach, drone by drone and moment by moment.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from planner.errors import InputError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("source", type=Path, help="a .skyc file, or a directory of .skyb files")
    parser.add_argument("-o", "--output", type=Path, required=True, help="SHOWDIR to write (created if missing)")
    parser.add_argument("--origin", help="LAT,LON,ALT of the show origin (degrees, metres AMSL); required for .skyb files")
    parser.add_argument("--heading", type=float, help="show heading, degrees clockwise from north (default: the file's, else 0)")
    parser.add_argument("--name", help="show name (default: the .skyc's title or the source's name)")
    parser.add_argument("--config", help="planner YAML whose dt_s and limits apply (default: the shipped one)")


def _origin(text: str) -> tuple[float, float, float]:
    try:
        lat, lon, alt = (float(v) for v in text.split(","))
    except ValueError:
        raise InputError(f"--origin: must be LAT,LON,ALT, got {text!r}") from None
    if not (-90 <= lat <= 90 and -180 <= lon <= 180):
        raise InputError(f"--origin: latitude must be within -90..90 and longitude within -180..180, got {text!r}")
    return lat, lon, alt


def read_source(source: Path):
    """The ``fleet.skybrush.convert.ForeignShow`` in a .skyc file or a directory of .skyb files."""
    from fleet.skybrush import convert, skyc

    if source.is_dir():
        files = sorted(source.glob("*.skyb"))
        if not files:
            raise InputError(f"{source}: no .skyb files")
        return convert.from_skyb_files([(str(f), f.read_bytes()) for f in files], source.name)
    if not source.is_file():
        raise InputError(f"{source}: no such file or directory")
    if source.suffix == ".skyb":
        return convert.from_skyb_files([(str(source), source.read_bytes())], source.stem)
    return skyc.decode(source.read_bytes(), str(source))


def imported_plan(show, dt: float, limits, origin, heading_deg: float, name: str):
    """A verified ``planner.show.ShowPlan`` of ``show`` sampled every ``dt`` s; violations are kept in its report."""
    from planner.scheduled import verify_tracks
    from planner.show import DEFAULT_POLICY, ShowPlan, show_id_of

    positions, colors = show.sample(dt)
    takeoff = positions[0].copy()
    report = verify_tracks(positions, dt, takeoff, positions[-1], limits)
    return ShowPlan(
        name=name,
        show_id=show_id_of(positions, colors, takeoff),
        dt=dt,
        positions=positions,
        colors=colors,
        takeoff=takeoff,
        origin=origin,
        heading_deg=heading_deg,
        phases=[("show", 0.0, round((positions.shape[0] - 1) * dt, 6))],
        policy=dict(DEFAULT_POLICY),
        report={"ok": bool(report.ok), "violations": list(report.violations), "figures": json.loads(json.dumps(report.figures, default=float))},
    )


def run(args: argparse.Namespace) -> int:
    from fleet.skybrush.lights import LightProgramError
    from planner.config import load_planner_config
    from planner.show import save_show

    config = load_planner_config(args.config)
    origin = _origin(args.origin) if args.origin else None
    show = read_source(args.source)
    origin = origin or show.origin
    if origin is None:
        raise InputError(f"{args.source}: carries no show origin: give --origin LAT,LON,ALT")
    heading = args.heading if args.heading is not None else (show.heading_deg or 0.0)
    try:
        plan = imported_plan(show, float(config.dt_s), config.limits, origin, heading, args.name or show.name)
    except LightProgramError as exc:
        raise InputError(f"{args.source}: {exc}") from None
    save_show(args.output, plan)
    for note in show.notes:
        print(f"import: note: {note}")
    figures = plan.report["figures"]
    print(
        f"import: {plan.positions.shape[1]} drones, {plan.duration_s:.2f} s at {1 / plan.dt:.0f} Hz from {args.source}; "
        f"max speed {figures['max_speed_mps']:.2f} m/s, accel {figures['max_accel_mps2']:.2f} m/s^2, "
        f"min separation {figures['min_separation_m']:.2f} m; "
        + ("within every limit" if plan.report["ok"] else f"{len(plan.report['violations'])} limit(s) broken: droneshow verify {args.output}")
    )
    print(f"wrote {args.output}")
    return 0
