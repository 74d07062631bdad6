"""Shared helpers for the operator-experience tests: recorded rich output, a real MQTT broker
(``gcs.broker.local_broker``, the one ``droneshow rehearse --stations`` starts)."""

from __future__ import annotations

import asyncio
import io
from collections.abc import Callable
from pathlib import Path

from rich.console import Console

from gcs.broker import LocalBroker, local_broker  # noqa: F401 (the tests' broker)

RTCM_CAPTURE = Path(__file__).resolve().parent / "data" / "rtcm" / "pygpsdata-RTCM3.log"


def recording_console(width: int = 140) -> Console:
    """A terminal-like console whose output is recorded (``export_text``) instead of shown."""
    return Console(record=True, width=width, file=io.StringIO(), force_terminal=True, color_system="truecolor")


async def wait_for_output(console: Console, predicate: Callable[[str], bool], timeout_s: float) -> str:
    """The first recorded frame text (since the last call) that satisfies ``predicate``; TimeoutError otherwise."""
    async with asyncio.timeout(timeout_s):
        while True:
            text = console.export_text(clear=True)
            if text and predicate(text):
                return text
            await asyncio.sleep(0.02)  # the console has no change notification; poll it, bounded by the timeout
