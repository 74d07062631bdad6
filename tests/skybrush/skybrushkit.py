"""Helpers of the Skybrush tests: run droneshow's command line, and play files through the libskybrush peer."""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import io
import os
import subprocess
import tempfile
from pathlib import Path
from types import SimpleNamespace

import numpy as np
from testkit import REPO

SAMPLER_SOURCE = Path(__file__).with_name("sbsample.c")
RECORD = np.dtype([("xyz", "<f4", 3), ("rgb", "u1", 4)])
"""One sample as sbsample.c writes it: x, y, z float32 metres, r, g, b, has_lights uint8."""


def libskybrush_source() -> Path | None:
    """$LIBSKYBRUSH_SRC, else shared/peers/libskybrush beside the clone or beside any parent of it."""
    if os.environ.get("LIBSKYBRUSH_SRC"):
        return Path(os.environ["LIBSKYBRUSH_SRC"])
    for parent in REPO.parents:
        candidate = parent / "shared" / "peers" / "libskybrush"
        if (candidate / "CMakeLists.txt").is_file():
            return candidate
    return None


def build_sampler(source: Path) -> Path:
    """Build libskybrush and the sampler once per source tree (cached in the temp dir, locked across workers)."""
    key = hashlib.sha1(f"{source.resolve()}:{SAMPLER_SOURCE.read_bytes().hex()}".encode()).hexdigest()[:12]
    root = Path(tempfile.gettempdir()) / f"droneshow-libskybrush-{key}"
    root.mkdir(parents=True, exist_ok=True)
    sampler = root / "sbsample"
    with open(root / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not sampler.is_file():
            build = root / "build"
            for command in (
                ["cmake", "-S", str(source), "-B", str(build), "-DCMAKE_BUILD_TYPE=Release"],
                ["cmake", "--build", str(build), "--target", "skybrush", "-j2"],
                ["cc", "-O1", "-I", str(source / "include"), "-o", str(sampler) + ".tmp", str(SAMPLER_SOURCE),
                 str(build / "src" / "libskybrush.a"), "-lstdc++", "-lm"],
            ):  # fmt: skip
                run = subprocess.run(command, capture_output=True, text=True, timeout=600)
                if run.returncode != 0:
                    raise RuntimeError(f"{' '.join(command[:3])}: {(run.stderr or run.stdout)[-500:]}")
            os.replace(str(sampler) + ".tmp", sampler)
    return sampler


def sample_with_libskybrush(sampler: Path, files: list[Path], dt: float, steps: int):
    """(positions (steps, n, 3) m in Skybrush's frame, colors (steps, n, 3), has_lights (n,)) as libskybrush plays the files."""
    run = subprocess.run([str(sampler), repr(dt), str(steps), *map(str, files)], capture_output=True, timeout=120)
    assert run.returncode == 0, run.stderr.decode(errors="replace")
    records = np.frombuffer(run.stdout, RECORD).reshape(len(files), steps)
    return (records["xyz"].astype(np.float64).transpose(1, 0, 2), records["rgb"][..., :3].transpose(1, 0, 2).astype(np.int64),
            records["rgb"][:, 0, 3].astype(bool))  # fmt: skip


def droneshow(*args: str) -> SimpleNamespace:
    """Run the droneshow command line in this process (its start-up is most of a small import's time);
    ``returncode``, ``stdout`` and ``stderr`` as from a subprocess."""
    from gcs.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(list(args))
        except SystemExit as exc:  # argparse
            code = exc.code if isinstance(exc.code, int) else 2
    return SimpleNamespace(returncode=code, stdout=out.getvalue(), stderr=err.getvalue())
