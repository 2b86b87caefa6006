"""Rate-limited reporting of rejected inputs: counted, never silently dropped.

A 500 Hz stream of invalid states must not become 500 statuses, diagnostics and log records per
second. Per input kind (``"lander state"``, ``"risk map"``) the first rejection is reported at
once; the ones that follow within ``period_s`` are only counted, and the next report (the next
rejection after the period, or :meth:`RejectionCounter.due` called from a timer) carries the
count and the latest reason.
"""

import threading
import time
from dataclasses import dataclass

from difftraj_ros.core.validation import bounded


@dataclass(frozen=True)
class Rejections:
    """One report: ``count`` rejections of ``what`` since the last report, the latest ``reason``,
    and ``total`` since the node started."""

    what: str
    reason: str
    count: int
    total: int

    @property
    def message(self):
        suffix = "" if self.count == 1 else f" ({self.count} rejected since the last report)"
        return f"{self.what} rejected: {bounded(self.reason)}{suffix}; {self.total} in all"


class RejectionCounter:
    """Counts rejections per input kind and says when one is due for a report (monotonic clock)."""

    def __init__(self, period_s=1.0, clock=time.monotonic):
        self.period_s, self._clock = period_s, clock
        self._lock = threading.Lock()
        self._kinds = {}   # what -> [unreported count, latest reason, total, last report time]

    def reject(self, what, reason):
        """Count one rejection; returns the :class:`Rejections` to report now, or None (counted)."""
        with self._lock:
            kind = self._kinds.setdefault(what, [0, "", 0, -float("inf")])
            kind[0] += 1
            kind[1] = reason
            kind[2] += 1
            return self._report(what, kind) if self._clock() - kind[3] >= self.period_s else None

    def due(self):
        """Reports of the kinds with unreported rejections whose period has passed."""
        with self._lock:
            now = self._clock()
            return [self._report(what, kind) for what, kind in self._kinds.items()
                    if kind[0] and now - kind[3] >= self.period_s]

    def totals(self):
        """``{what: rejections since the start}``."""
        with self._lock:
            return {what: kind[2] for what, kind in self._kinds.items()}

    def _report(self, what, kind):
        report = Rejections(what, kind[1], kind[0], kind[2])
        kind[0], kind[3] = 0, self._clock()
        return report
