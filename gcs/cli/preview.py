"""``droneshow preview SHOWDIR|PLAN.npz -o preview.html [--png DIR]``: look at a show before flying it."""

from __future__ import annotations

import argparse
from pathlib import Path

from planner.errors import InputError
from planner.preview import load_preview_source, write_png_frames, write_preview_html


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("source", type=Path, help="a SHOWDIR (from plan-show) or a PLAN.npz (from plan)")
    parser.add_argument("-o", "--output", type=Path, help="write the interactive 3D animation (HTML) here")
    parser.add_argument("--png", type=Path, metavar="DIR", help="write still frames (PNG) into DIR")
    parser.add_argument("--frames", type=int, default=150, help="animation frames at most (default 150)")
    parser.add_argument("--stills", type=int, default=6, help="still frames with --png (default 6)")
    parser.add_argument("--at", type=float, default=0.0, metavar="SECONDS", help="show time of the first frame shown (default 0)")
    parser.add_argument("--cdn", action="store_true", help="link plotly.js from its CDN instead of embedding it (smaller, needs network)")


def run(args: argparse.Namespace) -> int:
    if args.output is None and args.png is None:
        raise InputError("give -o preview.html and/or --png DIR")
    if args.frames < 2:
        raise InputError(f"--frames: must be >= 2, got {args.frames}")
    if args.stills < 1:
        raise InputError(f"--stills: must be >= 1, got {args.stills}")
    source = load_preview_source(args.source)
    if args.output is not None:
        path = write_preview_html(source, args.output, args.frames, offline=not args.cdn, initial_s=args.at)
        print(f"preview: {path} ({path.stat().st_size / 1e6:.1f} MB, {source.positions.shape[1]} drones, {source.duration_s:.1f} s)")
    if args.png is not None:
        stills = write_png_frames(source, args.png, args.stills)
        print(f"preview: {len(stills)} still frames in {args.png}")
    return 0
