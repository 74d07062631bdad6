"""The independent peer for Skybrush's formats: libskybrush (GPL-3, a test peer only, never shipped),
built from ``../shared/peers/libskybrush`` with cmake, and ``sbsample.c`` linked against it."""

from __future__ import annotations

import fcntl
import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import pytest

REPO = Path(__file__).parents[2]
SAMPLER_SOURCE = Path(__file__).with_name("sbsample.c")


def libskybrush_source() -> Path | None:
    """$LIBSKYBRUSH_SRC, else shared/peers/libskybrush beside the clone or beside any parent of it."""
    if os.environ.get("LIBSKYBRUSH_SRC"):
        return Path(os.environ["LIBSKYBRUSH_SRC"])
    for parent in REPO.parents:
        candidate = parent / "shared" / "peers" / "libskybrush"
        if (candidate / "CMakeLists.txt").is_file():
            return candidate
    return None


def _build(source: Path) -> Path:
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


@pytest.fixture(scope="session")
def libskybrush_sampler() -> Path:
    """Path of the sampler; the test is skipped, saying why, when libskybrush cannot be built here."""
    source = libskybrush_source()
    if source is None:
        pytest.skip("libskybrush peer not found (set LIBSKYBRUSH_SRC or place shared/peers/libskybrush beside the clone)")
    missing = [tool for tool in ("cmake", "cc") if shutil.which(tool) is None]
    if missing:
        pytest.skip(f"libskybrush peer not built: {', '.join(missing)} not installed")
    try:
        return _build(source)
    except (RuntimeError, OSError, subprocess.TimeoutExpired) as exc:
        pytest.skip(f"libskybrush peer could not be built: {exc}")
