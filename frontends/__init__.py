"""Frontends that subscribe to the engine's ticks (terminal monitor, stage view, 3D view).

They ship in the same wheel as ``pyengine``; their rendering dependencies are optional extras
(``duet[monitor]``, ``duet[stage]``, ``duet[view3d]``).
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from collections.abc import Callable

    from pyengine.engine import TickSnapshot
    from pyengine.wire import Telemetry


def wait_first(
    source: Callable[[], tuple[TickSnapshot, Telemetry] | None], timeout: float
) -> tuple[TickSnapshot, Telemetry]:
    """The first snapshot ``source`` gives, or TimeoutError after ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while True:
        got = source()
        if got is not None:
            return got
        if time.monotonic() > deadline:
            raise TimeoutError(f"no snapshot from the engine within {timeout:g} s")
        time.sleep(0.01)
