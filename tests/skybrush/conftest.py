"""The independent peer for Skybrush's formats: libskybrush (GPL-3, a test peer only, never shipped),
built from ``../shared/peers/libskybrush`` with cmake, and ``sbsample.c`` linked against it."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from skybrushkit import build_sampler, libskybrush_source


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
        return build_sampler(source)
    except (RuntimeError, OSError, subprocess.TimeoutExpired) as exc:
        pytest.skip(f"libskybrush peer could not be built: {exc}")
