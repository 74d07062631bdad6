"""The ``droneshow`` command line: the composition root of planner, fleet, ground station and simulator.

Each subcommand lives in its own module, which exposes ``add_arguments(parser)`` and
``run(args) -> int``. Modules are imported only when their command runs, so that
``droneshow plan`` does not pay for MAVLink or asyncio start-up.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import sys

from planner.errors import InputError

# name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "plan": ("gcs.cli.plan", "plan one formation transition into a PLAN.npz"),
    "verify": ("gcs.cli.verify", "check a PLAN.npz against every limit"),
    "plan-show": ("gcs.cli.plan_show", "plan a whole show (takeoff, formations, landing) into a SHOWDIR"),
    "sitl": ("gcs.cli.sitl", "run a simulated fleet that speaks MAVLink 2 over UDP"),
    "upload": ("gcs.cli.upload", "upload and verify show files on a fleet"),
    "rehearse": ("gcs.cli.rehearse", "fly a show on a simulated fleet that it starts"),
    "fly": ("gcs.cli.fly", "fly a show on a real fleet"),
    "reattach": ("gcs.cli.reattach", "take over a fleet already flying a show, after a station restart"),
    "keygen": ("gcs.cli.keygen", "write a new 32-byte MAVLink signing key (mode 0600)"),
    "provision": ("gcs.cli.provision", "give every drone of a fleet the fleet file's signing key (SETUP_SIGNING)"),
    "preview": ("gcs.cli.preview", "write an interactive 3D preview (HTML) or still frames of a show or plan"),
    "replay": ("gcs.cli.replay", "play a flight log back through the dashboard and rebuild the report"),
    "export": ("gcs.cli.export", "write a planned show as Skybrush files: a .skyb per drone and a .skyc"),
    "import": ("gcs.cli.import_show", "turn a Skybrush show (.skyc, or .skyb files) into a SHOWDIR, verified"),
    "agent": ("gcs.cli.agent", "on a drone's companion computer: fly shows on its stock PX4 or ArduPilot through MAVSDK"),
}


def _available_commands() -> dict[str, tuple[str, str]]:
    """The commands whose module is present in this build."""
    return {name: entry for name, entry in COMMANDS.items() if importlib.util.find_spec(entry[0]) is not None}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser_for(argv)
    args = parser.parse_args(argv)
    module = importlib.import_module(args._module)
    try:
        return int(module.run(args) or 0)
    except InputError as exc:
        print(f"droneshow {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"droneshow {args.command}: interrupted", file=sys.stderr)
        return 130


def build_parser_for(argv: list[str]) -> argparse.ArgumentParser:
    """A parser that knows the arguments of the command named in ``argv`` (all of them for --help)."""
    parser = argparse.ArgumentParser(prog="droneshow", description="Plan and fly drone light shows.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    wanted = argv[0] if argv else None
    for name, (module_name, help_text) in _available_commands().items():
        command_parser = sub.add_parser(name, help=help_text, description=help_text)
        command_parser.set_defaults(_module=module_name)
        if name == wanted:
            importlib.import_module(module_name).add_arguments(command_parser)
    return parser

