"""Progress of long work on stderr, through tqdm: count, share, rate, ETA; silent for work shorter than
``delay`` seconds."""
from __future__ import annotations

import sys


def format_seconds(s: float) -> str:
    s = max(0, int(round(s)))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


class Progress:
    """A progress bar of ``total`` items of ``unit``; ``stream=None`` prints nothing.

    Example:
        >>> bar = Progress(1000, "prep s1", unit="scen", stream=None)
        >>> bar.update(10)
        >>> bar.close()
    """

    def __init__(self, total: int, label: str, unit: str = "it", every_s: float = 1.0, stream=sys.stderr,
                 delay: float = 0.0):
        from tqdm import tqdm

        self.done, self.total = 0, total
        self.bar = None if stream is None else tqdm(total=total, desc=label, unit=unit, mininterval=every_s,
                                                    delay=delay, file=stream, dynamic_ncols=False, ncols=100)

    def update(self, n: int = 1, extra: str = "") -> None:
        self.done += n
        if self.bar is not None:
            if extra:
                self.bar.set_postfix_str(extra, refresh=False)
            self.bar.update(n)
            if self.done >= self.total:
                self.close()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None
