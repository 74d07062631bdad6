"""Reliability table: the demo show rehearsed on the simulated fleet under each fault file of config/faults/.

    python benchmarks/reliability.py [--drones 100] [--scenarios clean lossy-wifi ...]

Each scenario is one ``droneshow rehearse --no-ui --no-stdin --drones N [--faults FILE] [--signing-key KEY]
--report R`` subprocess (simulator and station on their own processes); the table is measured from the
reports, with upload time as a ratio to the fault-free run of the same invocation. "no RTK s" is the
fleet's total time without RTK fixed (drone-seconds) and the worst drone's; "lost at" is the last known
position (show frame, m) of each drone that did not come down.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
FAULTS = REPO / "config" / "faults"
SCENARIOS = {  # name: (fault file, signed, what is injected)
    "clean": (None, False, "no faults (baseline)"),
    "signed": (None, True, "keyless fleet provisioned with SETUP_SIGNING, then every frame signed"),
    "lossy-wifi": ("lossy-wifi.yaml", False, "20 % loss each way, 50 ± 30 ms latency, every drone"),
    "corrupt-quarter-pct": ("corrupt-quarter-pct.yaml", False, "1 byte flipped in 10 % of datagrams (0.26 % of telemetry bytes)"),
    "corrupt-1pct": ("corrupt-1pct.yaml", False, "1 byte flipped in 40 % of datagrams (1 % of telemetry bytes)"),
    "die-2pct": ("die-2pct.yaml", False, "drones 17 and 63 die at fleet time 60 s"),
    "rtk-outage-10s": ("rtk-outage-10s.yaml", False, "no RTK corrections for 10 s at fleet time 60 s"),
}
TIMEOUT_S = 900


def rehearse(drones: int, faults: str | None, key: Path | None, report: Path) -> tuple[int, float, str]:
    """Run one rehearsal (signed with the key file ``key`` when given); returns (exit code, wall seconds, the command line)."""
    command = [sys.executable, "-m", "gcs.cli", "rehearse", "--no-ui", "--no-stdin", "--drones", str(drones), "--report", str(report),
               "--log", str(report.with_suffix(".jsonl"))]
    if faults is not None:
        command += ["--faults", str(FAULTS / faults)]
    if key is not None:
        command += ["--signing-key", str(key)]
    started = time.monotonic()
    run = subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=TIMEOUT_S)
    shown = "droneshow " + " ".join(command[3:]).replace(str(REPO) + "/", "").replace(str(report.with_suffix(".jsonl")), "flight.jsonl").replace(str(report), "r.json").replace(str(key), "show.key")
    return run.returncode, time.monotonic() - started, shown


def row(name: str, code: int, wall_s: float, report: dict | None, clean_upload_s: float | None) -> list[str]:
    if report is None:
        return [name, f"exit {code}", "-", "-", "-", "-", "-", "-", "-", "-", f"{wall_s:.0f}"]
    rejected = sum(report.get("extra", {}).get("link_rejected", {}).values())
    ratio = f" ({report['upload_s'] / clean_upload_s:.2f}x)" if clean_upload_s else ""
    failures = report["failures"]
    no_rtk = report.get("rtk_not_fixed_s", {})
    lost = "; ".join(f"{who.rsplit('/', 1)[0].rsplit(':', 1)[1]}: ({', '.join(f'{v:.1f}' for v in xyz)})"
                     for who, xyz in report.get("last_known_m", {}).items())
    return [
        name,
        f"{report['landed']}/{report['drones']}",
        f"{report['upload_s']:.2f}{ratio}",
        f"{report['start_spread_ms']:.1f}",
        f"{100 * report['rtk_fixed_fraction']:.1f}",
        f"{sum(no_rtk.values()):.0f} / {max(no_rtk.values(), default=0):.1f}",
        str(report["alerts"]),
        str(rejected),
        lost[:60] or "-",
        "; ".join(failures)[:70] if failures else "-",
        f"{wall_s:.0f}",
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drones", type=int, default=100)
    parser.add_argument("--scenarios", nargs="+", choices=list(SCENARIOS), default=list(SCENARIOS))
    args = parser.parse_args()
    rows, commands, clean_upload_s = [], [], None
    with tempfile.TemporaryDirectory(prefix="droneshow-reliability-") as tmp:
        key = Path(tmp) / "show.key"
        subprocess.run([sys.executable, "-m", "gcs.cli", "keygen", str(key)], cwd=REPO, check=True, capture_output=True)
        for name in args.scenarios:
            faults, signed, injected = SCENARIOS[name]
            report_path = Path(tmp) / f"{name}.json"
            code, wall_s, command = rehearse(args.drones, faults, key if signed else None, report_path)
            report = json.loads(report_path.read_text()) if report_path.is_file() else None
            if name == "clean" and report is not None:
                clean_upload_s = report["upload_s"]
            rows.append(row(name, code, wall_s, report, clean_upload_s if name != "clean" else None))
            commands.append((name, injected, command))
            print(f"# {name}: exit {code} in {wall_s:.0f} s", file=sys.stderr, flush=True)
    header = ["scenario", "landed", "upload s (vs clean)", "start spread ms", "RTK fixed %", "no RTK s (fleet / worst)", "alerts",
              "link rejects", "lost at (port: x, y, z m)", "failures", "wall s"]
    widths = [max(len(str(r[i])) for r in [header, *rows]) for i in range(len(header))]
    for r in [header, ["-" * w for w in widths], *rows]:
        print("  ".join(str(c).ljust(w) for c, w in zip(r, widths)))
    print()
    for name, injected, command in commands:
        print(f"{name}: {injected}\n    {command}")


if __name__ == "__main__":
    main()
