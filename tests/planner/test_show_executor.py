"""plan-show's executors: a Dask cluster on 127.0.0.1 plans the same show, byte for byte, as the local pool."""

import hashlib
import socket
import subprocess
import time
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from pathlib import Path

import distributed
import numpy as np
import pytest

from config import config_path
from gcs.cli import main
from gcs.cli.plan_show import CONNECT_TIMEOUT_S
from planner.show import CSV_CHUNK_DRONES, ShowPlan, plan_show, save_show
from testkit import run_droneshow

DEMO = config_path("shows", "demo.yaml")
DRONES = "16"


def plan_show_cli(output: Path, *extra: str, timeout_s: float = 120) -> subprocess.CompletedProcess:
    return run_droneshow("plan-show", "-o", str(output), "--drones", DRONES, *extra, timeout_s=timeout_s)


def digests(showdir: Path) -> dict[str, str]:
    """sha256 of every file in a SHOWDIR, by relative path."""
    return {str(p.relative_to(showdir)): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(showdir.rglob("*")) if p.is_file()}


def closed_tcp_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@pytest.fixture(scope="module")
def cluster():
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  scheduler_port=0, dashboard_address="127.0.0.1:0") as local:
        yield local


@pytest.mark.xdist_group("processes")
@pytest.mark.timeout(240)
def test_dask_cluster_plans_the_same_showdir_as_the_local_pool(cluster, tmp_path):
    address = cluster.scheduler_address.replace("tcp://", "dask://")
    on_cluster = plan_show_cli(tmp_path / "cluster", "--executor", address, "--landings-grid", "0.5")
    assert on_cluster.returncode == 0, on_cluster.stderr
    local = plan_show_cli(tmp_path / "local", "--landings-grid", "0.5")
    assert local.returncode == 0, local.stderr
    files = digests(tmp_path / "local")
    show_files = [name for name in files if not name.startswith("landings/")]
    assert len(show_files) == int(DRONES) + 3  # show.npz, show.json, report.json and one CSV per drone
    assert "landings/index.json" in files  # and the stored landings, planned on the cluster too
    assert digests(tmp_path / "cluster") == files
    # the cluster did plan them: the transitions, the free return and the staged return
    planned = cluster.scheduler.task_prefixes
    assert sum(planned["plan_scheduled"].state_counts.values()) >= 4 and "staged_return" in planned


def test_any_executor_plans_the_same_show():
    default = plan_show(DEMO, n_drones=12)
    with ThreadPoolExecutor(max_workers=3) as threads:
        threaded = plan_show(DEMO, n_drones=12, executor=threads)
    assert threaded.positions.tobytes() == default.positions.tobytes()
    assert threaded.colors.tobytes() == default.colors.tobytes() and threaded.show_id == default.show_id


def test_csv_writer_processes_write_the_same_files_as_one_process(tmp_path):
    rng = np.random.default_rng(7)
    steps, n = 30, 2 * CSV_CHUNK_DRONES + 3
    show = ShowPlan(name="random", show_id=0, dt=0.04, positions=rng.normal(scale=30.0, size=(steps, n, 3)),
                    colors=rng.integers(0, 256, size=(steps, n, 3), dtype=np.uint8), takeoff=np.zeros((n, 3)),
                    origin=(47.0, 8.0, 400.0), heading_deg=0.0, phases=[("hold", 0.0, 1.16)], policy={})
    save_show(tmp_path / "one", show)
    with ProcessPoolExecutor(max_workers=2) as writers:
        save_show(tmp_path / "pool", show, writers=writers)
    files = digests(tmp_path / "one")
    assert len(files) == n + 3 and digests(tmp_path / "pool") == files
    last_row = (tmp_path / "pool" / "drones" / f"drone_{n - 1:04d}.csv").read_text().splitlines()[-1]
    x, y, z = show.positions[-1, n - 1]
    r, g, b = show.colors[-1, n - 1]
    assert last_row == f"{round((steps - 1) * 40)},{x:.3f},{y:.3f},{z:.3f},{r},{g},{b}"


@pytest.mark.timeout(120)
def test_unreachable_scheduler_is_one_line_and_exit_2_within_the_connect_timeout(tmp_path):
    began = time.monotonic()
    result = plan_show_cli(tmp_path / "out", "--executor", f"dask://127.0.0.1:{closed_tcp_port()}", timeout_s=90)
    elapsed = time.monotonic() - began
    assert result.returncode == 2
    assert result.stderr.count("\n") == 1 and "no Dask scheduler reachable" in result.stderr, result.stderr
    assert "Traceback" not in result.stderr
    assert CONNECT_TIMEOUT_S <= elapsed < CONNECT_TIMEOUT_S + 30  # start-up and imports aside
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("spec, says", [
    ("dask://127.0.0.1", "must be dask://HOST:PORT"),
    ("dask://:8786", "must be dask://HOST:PORT"),
    ("dask://127.0.0.1:port", "must be dask://HOST:PORT"),
    ("dask://127.0.0.1:70000", "must be dask://HOST:PORT"),
    ("ray://127.0.0.1:6379", "must be 'local' or dask://HOST:PORT"),
    ("cluster", "must be 'local' or dask://HOST:PORT"),
])
def test_malformed_executor_is_one_line_and_exit_2(tmp_path, capsys, spec, says):
    assert main(["plan-show", "-o", str(tmp_path / "out"), "--drones", DRONES, "--executor", spec]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and says in err and spec in err
    assert not (tmp_path / "out").exists()
