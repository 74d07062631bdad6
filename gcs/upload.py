"""Upload show files to many drones at once: bounded concurrency, resume, CRC32 check, progress."""

from __future__ import annotations

import asyncio
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from typing import TypeVar

from fleet.mavlink.ftp import FtpError, FtpErrorCode, FtpOperationError, FtpTimeoutError, mavftp_crc32
from fleet.mavlink.link import MavlinkLink
from fleet.state import DroneId
from gcs.ftp import FtpClient, WriteTimeoutError
from gcs.retry import Backoff

SHOW_FILE_PATH = "/show/show.bin"
T = TypeVar("T")


@dataclass(frozen=True)
class UploadPolicy:
    """How hard to try: drones in parallel, writes in flight per drone, and each drone's budget.

    A request that runs out of ``backoff`` attempts is not the end: the upload resumes from the last
    acknowledged offset (a timed-out open, terminate or CRC read is simply repeated) as long as the
    drone's ``deadline_s`` has not passed and fewer than ``max_resumes`` resumes were spent. At 20 %
    loss each way a request fails its 7 attempts with p = 0.36**7 < 0.1 %, so resumes are rare and
    the deadline, not the count, is what bounds an upload to a drone that went away.

    The timeouts grow gently (x1.25): losses on Wi-Fi are not congestion, and at 20 % loss each way
    with 50 +- 30 ms latency, uploading to 100 simulated drones took 5.8 s on average against 8.9 s
    with x1.5 (7 interleaved runs each, one ``droneshow sitl`` on config/faults/lossy-wifi.yaml).
    """

    concurrency: int = 64
    window: int = 8
    deadline_s: float = 90.0
    max_resumes: int = 40
    max_reuploads: int = 2
    backoff: Backoff = Backoff(max_retries=6, base_timeout_s=0.25, factor=1.25, max_timeout_s=2.0)


@dataclass
class UploadResult:
    """Per-drone outcome: the drones verified by CRC, a reason for each failure, and the wall time."""

    verified: list[DroneId] = field(default_factory=list)
    failures: dict[DroneId, str] = field(default_factory=dict)
    elapsed_s: float = 0.0


class _ResumeBudget:
    """Repeats a timed-out step while the upload's deadline and resume count allow, else re-raises."""

    def __init__(self, policy: UploadPolicy) -> None:
        self.deadline_s = time.monotonic() + policy.deadline_s
        self.left = policy.max_resumes

    def spend(self, exc: FtpError) -> None:
        """Account for one resume after ``exc``; re-raise it when the budget is gone."""
        self.left -= 1
        if self.left < 0 or time.monotonic() >= self.deadline_s:
            raise exc

    async def repeat(self, step: Callable[[], Awaitable[T]]) -> T:
        """``await step()``, repeated after each FtpTimeoutError within the budget."""
        while True:
            try:
                return await step()
            except FtpTimeoutError as exc:
                self.spend(exc)


async def upload_file(
    link: MavlinkLink,
    drone: DroneId,
    data: bytes,
    path: str = SHOW_FILE_PATH,
    policy: UploadPolicy = UploadPolicy(),
    progress: Callable[[int], None] | None = None,
) -> None:
    """Write ``data`` to ``path`` on ``drone`` and check the drone's CRC32 of it.

    Timed-out steps resume within the policy's budget (see :class:`UploadPolicy`); a CRC mismatch
    uploads the whole file again (up to ``max_reuploads`` times).
    Raises :class:`~fleet.mavlink.ftp.FtpError` when the budget is spent.
    """
    expected_crc = mavftp_crc32(data)
    budget = _ResumeBudget(policy)
    async with FtpClient(link, drone, policy.backoff, policy.window) as ftp:
        for _ in range(policy.max_reuploads + 1):
            await _write_file(ftp, path, data, budget, progress)
            crc = await budget.repeat(lambda: ftp.crc32(path))
            if crc == expected_crc:
                return
        raise FtpError(f"CRC32 {crc:08x} != {expected_crc:08x} after {policy.max_reuploads + 1} uploads")


async def _write_file(ftp: FtpClient, path: str, data: bytes, budget: _ResumeBudget, progress) -> None:
    """Create ``path``, write ``data`` (resuming from the acknowledged prefix) and close the session."""
    session = await budget.repeat(lambda: _open(ftp, path, truncate=True))
    offset = 0
    while True:
        try:
            await ftp.write(session, data, offset, progress)
            break
        except WriteTimeoutError as exc:
            budget.spend(exc)
            offset = exc.acked_offset
        except FtpOperationError as exc:  # the drone forgot the session (e.g. it was reset): reopen
            if exc.error != FtpErrorCode.INVALID_SESSION:
                raise
            budget.spend(exc)
        session = await budget.repeat(lambda: _open(ftp, path, truncate=False))
    await budget.repeat(lambda: ftp.terminate(session))


async def _open(ftp: FtpClient, path: str, truncate: bool) -> int:
    """Open ``path`` for writing; if the drone has no session left (a stale one), reset and retry once."""
    try:
        return await ftp.open_for_write(path, truncate)
    except FtpOperationError as exc:
        if exc.error != FtpErrorCode.NO_SESSIONS_AVAILABLE:
            raise
        await ftp.reset_sessions()
        return await ftp.open_for_write(path, truncate)


async def upload_fleet(
    link: MavlinkLink,
    files: dict[DroneId, bytes],
    policy: UploadPolicy = UploadPolicy(),
    progress: Callable[[int], None] | None = None,
    path: str = SHOW_FILE_PATH,
) -> UploadResult:
    """Upload each drone's file to ``path``, ``policy.concurrency`` drones at a time; never raises per drone."""
    result = UploadResult()
    gate = asyncio.Semaphore(policy.concurrency)
    started = time.monotonic()

    async def one(drone: DroneId, data: bytes) -> None:
        async with gate:
            try:
                await upload_file(link, drone, data, path, policy=policy, progress=progress)
                result.verified.append(drone)
            except FtpError as exc:
                result.failures[drone] = f"upload failed: {exc}"

    await asyncio.gather(*(one(drone, data) for drone, data in files.items()))
    result.elapsed_s = time.monotonic() - started
    return result
