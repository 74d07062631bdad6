"""``droneshow plan-show SHOW.yaml -o SHOWDIR/ [--drones N] [--landings-grid S] [--executor dask://HOST:PORT]``: plan,
verify and write a whole show, and the landing from every point of its landing grid (gcs.landing_files)."""

from __future__ import annotations

import argparse
import contextlib
import shutil
import time
from collections.abc import Iterator
from concurrent.futures import Executor, ProcessPoolExecutor
from urllib.parse import urlsplit

from config import config_path
from planner.errors import InputError

CONNECT_TIMEOUT_S = 5.0
"""How long plan-show tries to reach a Dask scheduler before it gives up: a scheduler on the
same network answers within milliseconds, and Dask retries the connection until this runs out."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("show", nargs="?", default=None, help="show YAML (default: the embedded config/shows/demo.yaml)")
    parser.add_argument("-o", "--output", required=True, help="SHOWDIR to write (created if missing)")
    parser.add_argument("--drones", type=int, default=None, help="number of drones (regenerates generated formations)")
    parser.add_argument("--config", default=None, help="planner YAML (default: config/planner.yaml)")
    parser.add_argument(
        "--landings-grid", type=float, default=None, metavar="S",
        help="show time between two stored landings, 0 for none (default: the show's landings.grid_s, else none)",
    )
    parser.add_argument(
        "--executor", default="local",
        help="where the transitions are planned: local (a process pool, one process per core; the default) "
             "or dask://HOST:PORT (the scheduler of a running Dask cluster; needs droneshow[cluster])",
    )


def run(args: argparse.Namespace) -> int:
    from gcs.landing_files import LANDINGS_DIR, plan_stored_landings
    from planner.config import load_planner_config
    from planner.landing_grid import DEFAULT_GRID_S, landing_grid_s
    from planner.show import plan_show, save_show

    began = time.perf_counter()
    config = load_planner_config(args.config) if args.config else None
    show_yaml = args.show or config_path("shows", "demo.yaml")
    grid_s = landing_grid_s(show_yaml) if args.landings_grid is None else args.landings_grid
    if not 0 <= grid_s <= 60:
        raise InputError(f"--landings-grid: must be 0..60 s (0: no stored landings), got {grid_s}")
    # one local pool plans (unless a cluster does) and then writes the drones' CSV files
    with ProcessPoolExecutor() as local, open_executor(args.executor) as cluster:
        show = plan_show(show_yaml, n_drones=args.drones, config=config, executor=cluster or local)
        planned_s = time.perf_counter() - began
        save_show(args.output, show, writers=local)
        shutil.rmtree(f"{args.output}/{LANDINGS_DIR}", ignore_errors=True)  # a re-planned show's old landings
        landings = plan_stored_landings(show, grid_s, cluster or local, config) if grid_s > 0 else None
        if landings is not None:
            landings.save(args.output)
    print(
        f"show {show.name!r} id {show.show_id:#010x}: {show.positions.shape[1]} drones, {show.duration_s:.1f} s, "
        f"verified ({len(show.report.get('violations', []))} violations), planned in {planned_s:.1f} s"
    )
    if landings is not None:
        methods = sorted({m["method"] for m in landings.meta})
        print(f"  landings: {len(landings.grid.samples)} grid points {grid_s:g} s apart, {len(landings.meta)} distinct "
              f"({', '.join(methods)}), verified and encoded; {time.perf_counter() - began:.1f} s in all")
    else:
        print(f"  landings: none stored (--landings-grid {DEFAULT_GRID_S:g}, or 'landings: {{grid_s: {DEFAULT_GRID_S:g}}}' in the "
              "show YAML, plans and verifies one from every point of a grid: a 'land' then flies it, nothing planned)")
    for name, t0, t1 in show.phases:
        print(f"  {t0:7.2f} - {t1:7.2f} s  {name}")
    print("  whole show: " + _figures(show.report["figures"]))
    for transition in show.report["transitions"]:
        print(f"  transition {transition['name']}: " + _figures({k: v for k, v in transition.items() if k != "name"}))
    print(f"wrote {args.output}")
    return 0


def _figures(figures: dict) -> str:
    """``name value, ...`` of the scalar figures, floats to 3 decimals."""
    return ", ".join(f"{k} {v:.3f}" if isinstance(v, float) else f"{k} {v}" for k, v in figures.items() if not isinstance(v, (dict, list)))


@contextlib.contextmanager
def open_executor(spec: str) -> Iterator[Executor | None]:
    """The executor that ``--executor`` names: None for ``local`` (plan_show's own process pool), or a
    connected Dask cluster's. InputError in one line for a bad address or an unreachable scheduler."""
    if spec == "local":
        yield None
        return
    address = _dask_address(spec)
    try:
        from distributed import Client
    except ImportError:
        raise InputError(f"--executor {spec}: needs the 'distributed' package (pip install 'droneshow[cluster]')") from None
    try:
        client = Client(address, timeout=CONNECT_TIMEOUT_S, set_as_default=False)
    except (OSError, TimeoutError) as exc:
        raise InputError(f"--executor {spec}: no Dask scheduler reachable at {address} ({exc})") from None
    try:
        yield client.get_executor(pure=False)
    finally:
        client.close()


def _dask_address(spec: str) -> str:
    """``dask://HOST:PORT`` -> the scheduler's ``tcp://HOST:PORT``; InputError naming what is wrong."""
    parts = urlsplit(spec)
    if parts.scheme != "dask":
        raise InputError(f"--executor {spec}: must be 'local' or dask://HOST:PORT")
    try:
        port = parts.port
    except ValueError:
        port = None
    if not parts.hostname or not port or parts.path not in ("", "/") or parts.query:
        raise InputError(f"--executor {spec}: must be dask://HOST:PORT, with the scheduler's host and port")
    host = f"[{parts.hostname}]" if ":" in parts.hostname else parts.hostname
    return f"tcp://{host}:{port}"
