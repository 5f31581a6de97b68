"""A dependency-free progress line: count, share, rate, ETA, printed to stderr at most every ``every_s``."""
from __future__ import annotations

import sys
import time


def format_seconds(s: float) -> str:
    s = max(0, int(round(s)))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


class Progress:
    """Example:
        >>> bar = Progress(1000, "prep s1", unit="scen", stream=None)
        >>> bar.update(10)
    """

    def __init__(self, total: int, label: str, unit: str = "it", every_s: float = 1.0, stream=sys.stderr):
        self.total, self.label, self.unit, self.every_s, self.stream = total, label, unit, every_s, stream
        self.done = 0
        self.start = self._last = time.perf_counter()

    def update(self, n: int = 1, extra: str = "") -> None:
        self.done += n
        now = time.perf_counter()
        if self.stream is not None and (now - self._last >= self.every_s or self.done >= self.total):
            self._last = now
            self.stream.write(self.line(extra) + ("\n" if self.done >= self.total else "\r"))
            self.stream.flush()

    def line(self, extra: str = "") -> str:
        elapsed = time.perf_counter() - self.start
        rate = self.done / elapsed if elapsed > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else float("nan")
        share = 100.0 * self.done / max(self.total, 1)
        eta_s = format_seconds(eta) if eta == eta else "?"
        return (f"{self.label}: {self.done}/{self.total} {share:5.1f}%  {rate:8.2f} {self.unit}/s  "
                f"elapsed {format_seconds(elapsed)}  ETA {eta_s}{('  ' + extra) if extra else ''}")
