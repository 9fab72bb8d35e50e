"""Flow control of the display channels: a slow client never falls seconds behind (ROS-free).

The SDK's per-client queue (``message_backlog``) drops its oldest messages only once the
socket is full, and on loopback the kernel's socket buffers hold megabytes: a page that took
its messages slower than the bridge sent them (a browser starved of CPU on a 2-core machine)
showed poses 76 s old, and the delay only grew. So the page acknowledges: about ten times a
second it publishes on the client channel ``frontend/ack`` the log time of the newest message
it has handled (the log time is the bridge's own clock, stamped on every message it sends, so
no clock is compared across machines). The bridge holds the display channels back -- it skips
a display tick, and counts it -- while the newest display message it sent is more than
``max_in_flight_s`` ahead of what a client has acknowledged, and sends again once that client
caught up: what reaches the page is never older than about that. A client that never
acknowledges (Foxglove Studio) is not waited for, nor is one whose last acknowledgement is
older than ``stale_after_s`` (a hidden browser tab runs its timers once a second or less).
The display is shared by all clients, so the slowest acknowledging client sets its pace.
"""

from __future__ import annotations

from dataclasses import dataclass
import json
import math
import threading


class AckError(ValueError):
    """A ``frontend/ack`` message that is no acknowledgement (the message says why)."""


def parse_ack(data: bytes) -> float:
    """The acknowledged log time [s, the bridge's wall clock] of a ``frontend/ack`` message:
    JSON ``{"log_time_s": <number>}``."""
    try:
        message = json.loads(data)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise AckError(f'frontend/ack: no JSON ({exc})') from None
    value = message.get('log_time_s') if isinstance(message, dict) else None
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value) or value < 0:
        raise AckError('frontend/ack: needs {"log_time_s": <finite number >= 0>}')
    return float(value)


@dataclass(frozen=True)
class FlowLimits:
    max_in_flight_s: float = 0.25
    """Most the display may run ahead of an acknowledging client [s]."""
    stale_after_s: float = 5.0
    """A client whose last acknowledgement came longer ago [s] is not waited for."""

    def __post_init__(self) -> None:
        for name in ('max_in_flight_s', 'stale_after_s'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f'{name} must be a finite number > 0, got {value!r}')


class DisplayFlow:
    """The acknowledgements of each client and whether the display may send now.

    Thread-safe: the acknowledgements come on the SDK's threads, the display asks on the
    ROS thread. Times are seconds: ``log_time_s`` on the bridge's wall clock (the log times
    it stamps), ``now_s`` on a monotonic clock (when an acknowledgement came).
    """

    def __init__(self, limits: FlowLimits) -> None:
        self.limits = limits
        self._lock = threading.Lock()
        self._acked: dict[int, tuple[float, float]] = {}  # client -> (log_time_s, came_s)
        self._last_sent_s: float | None = None
        self.ticks_held = 0
        """Display ticks skipped because a client was behind."""

    def acknowledged(self, client_id: int, log_time_s: float, now_s: float) -> None:
        with self._lock:
            previous = self._acked.get(client_id)
            if previous is not None and previous[0] > log_time_s:
                log_time_s = previous[0]  # an older acknowledgement overtaken: keep the newer
            self._acked[client_id] = (log_time_s, now_s)

    def forget(self, client_id: int) -> None:
        """The client left (or unsubscribed from the display)."""
        with self._lock:
            self._acked.pop(client_id, None)

    def behind_s(self, now_s: float) -> float:
        """How far the newest display message sent is ahead of the slowest acknowledging
        client [s] (0 when none is waited for)."""
        with self._lock:
            sent = self._last_sent_s
            if sent is None:
                return 0.0
            stale = self.limits.stale_after_s
            lags = [sent - acked for acked, came in self._acked.values()
                    if now_s - came <= stale]
        return max([0.0, *lags])

    def may_send(self, now_s: float) -> bool:
        """Whether to send this display tick (a held tick is counted)."""
        if self.behind_s(now_s) <= self.limits.max_in_flight_s:
            return True
        with self._lock:
            self.ticks_held += 1
        return False

    def sent(self, log_time_s: float) -> None:
        """A display tick went out with this log time."""
        with self._lock:
            self._last_sent_s = log_time_s

    def clients(self, now_s: float) -> int:
        """Clients that acknowledge (and are waited for)."""
        with self._lock:
            return sum(1 for _t, came in self._acked.values()
                       if now_s - came <= self.limits.stale_after_s)
