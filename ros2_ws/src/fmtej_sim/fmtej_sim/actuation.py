"""
The delay a closed loop has between a measurement and the actuator command it causes.

Measured where the simulation can see both ends on one clock: the plant node (from the
shoulder sample it publishes to the next effort command that arrives) and the emulated drive
(from the position answer it sends to the next output command, U or V, that it parses). Each
command is counted once, against the newest sample before it; a sample with no command before
the next sample is not counted. The plant applies a command at its next step, so add up to
one plant period for the torque on the arm. Pure code: no ROS.
"""

from collections import deque
from collections.abc import Sequence
import threading
import time

import numpy as np


class ActuationDelays:
    """
    Sample-to-command delays (s, monotonic clock), newest last, thread safe.

    :param maxlen: how many delays are kept between two :meth:`take` calls.
    """

    def __init__(self, maxlen=10000):
        self._delays = deque(maxlen=maxlen)
        self._sample_time = None
        self._lock = threading.Lock()

    def sample(self, now: float | None = None) -> None:
        """Record that a measurement went out at ``now`` (default: the monotonic clock)."""
        with self._lock:
            self._sample_time = time.monotonic() if now is None else now

    def command(self, now: float | None = None) -> None:
        """Record that a command arrived at ``now``; the first after a sample records the delay."""
        now = time.monotonic() if now is None else now
        with self._lock:
            if self._sample_time is not None:
                self._delays.append(now - self._sample_time)
                self._sample_time = None

    def take(self) -> list[float]:
        """
        Return the delays recorded since the last call (s), oldest first.

        The store is emptied.
        """
        with self._lock:
            out = list(self._delays)
            self._delays.clear()
        return out


def delay_summary(delays: Sequence[float]) -> dict[str, float]:
    """{key: value} for /diagnostics: count, and p50/p90/max (ms) when there are any."""
    out: dict[str, float] = {'actuation_delays': len(delays)}
    if delays:
        p50, p90 = np.percentile(np.asarray(delays), [50, 90])
        out.update(actuation_delay_p50_ms=1e3 * p50, actuation_delay_p90_ms=1e3 * p90,
                   actuation_delay_max_ms=1e3 * max(delays))
    return out
