"""Helpers of the Skybrush tests: run droneshow's command line, and play files through the libskybrush peer."""

from __future__ import annotations

import contextlib
import io
import subprocess
from pathlib import Path
from types import SimpleNamespace

import numpy as np

RECORD = np.dtype([("xyz", "<f4", 3), ("rgb", "u1", 4)])
"""One sample as sbsample.c writes it: x, y, z float32 metres, r, g, b, has_lights uint8."""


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
