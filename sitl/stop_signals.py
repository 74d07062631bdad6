"""Stopping a long-running simulator process: SIGINT/SIGTERM, or a duration."""

from __future__ import annotations

import asyncio
import contextlib
import signal

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class StopSignals:
    """SIGINT and SIGTERM are caught while inside ``with`` (in a running event loop), so that the
    process can shut down cleanly; one that comes during start-up is kept for ``wait``."""

    def __enter__(self) -> "StopSignals":
        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        for sig in SIGNALS:
            self._loop.add_signal_handler(sig, self._stop.set)
        return self

    def __exit__(self, *exc_info) -> None:
        for sig in SIGNALS:
            self._loop.remove_signal_handler(sig)

    async def wait(self, duration_s: float | None) -> None:
        """Until a signal has come, or ``duration_s`` has passed (None: no limit)."""
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(self._stop.wait(), duration_s)
