"""The statistics the report's verdicts rest on: seeds are the unit of replication, so every comparison of two
algorithms is a paired-by-seed t interval (seed ``k`` of each trained on the same set with the same seed), and a
comparison with a deterministic method (AGA, the myopic heuristic: one figure per scenario set) a one-sample t
interval of the seeds' differences from it. Spreads are sample standard deviations (``ddof = 1``).

Example:
    >>> d = paired([1.0, 2.0, 3.0], [0.5, 1.5, 2.0])
    >>> round(d.mean, 3), d.n, round(d.t, 2)
    (0.667, 3, 4.0)
    >>> bool(d.lo < 0 < d.hi)  # three seeds: the 95 % interval still holds 0
    True
"""
from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

LEVEL = 0.95


@dataclasses.dataclass(frozen=True)
class Difference:
    """``mean`` of the per-seed differences ``a - b`` with its ``level`` t interval ``[lo, hi]``, the sample
    std of the differences, the t statistic and the number of seeds ``n`` (degrees of freedom ``n - 1``)."""

    mean: float
    lo: float
    hi: float
    sd: float
    t: float
    n: int

    def sign(self) -> int:
        """+1 where the whole interval lies above 0, -1 where below, 0 where it holds 0 (or cannot be made)."""
        if not np.isfinite(self.lo) or not np.isfinite(self.hi):
            return 0
        return 1 if self.lo > 0 else -1 if self.hi < 0 else 0

    def record(self, scale: float = 1.0) -> dict:
        return {"mean": self.mean * scale, "lo": self.lo * scale, "hi": self.hi * scale, "sd": self.sd * scale,
                "t": self.t, "n": self.n}

    def text(self, scale: float = 100.0, unit: str = " points", digits: int = 2) -> str:
        """``+1.23 points (95 % CI +0.45 to +2.01; t = 4.1, 4 df)``."""
        if self.n < 2:
            return f"{self.mean * scale:+.{digits}f}{unit} (one seed: no interval)"
        return (f"{self.mean * scale:+.{digits}f}{unit} (95 % CI {self.lo * scale:+.{digits}f} to "
                f"{self.hi * scale:+.{digits}f}; t = {self.t:.1f}, {self.n - 1} df)")


def _finite(x: Sequence[float]) -> np.ndarray:
    return np.asarray([np.nan if v is None else v for v in x], float)


def one_sample(d: Sequence[float], level: float = LEVEL) -> Difference:
    """The mean of ``d`` with its t interval (``d``: one value a seed; NaN entries are dropped)."""
    from scipy import stats

    d = _finite(d)
    d = d[np.isfinite(d)]
    n = int(d.size)
    if n == 0:
        return Difference(np.nan, np.nan, np.nan, np.nan, np.nan, 0)
    mean = float(d.mean())
    if n < 2:
        return Difference(mean, np.nan, np.nan, np.nan, np.nan, n)
    sd = float(d.std(ddof=1))
    se = sd / np.sqrt(n)
    half = float(stats.t.ppf(0.5 + level / 2, n - 1)) * se
    t = mean / se if se > 0 else (np.inf if mean > 0 else -np.inf if mean < 0 else 0.0)
    return Difference(mean, mean - half, mean + half, sd, float(t), n)


def paired(a: Sequence[float], b: Sequence[float], level: float = LEVEL) -> Difference:
    """``a - b`` paired by seed (``a[k]`` and ``b[k]`` the same seed; a seed missing from either is dropped)."""
    a, b = _finite(a), _finite(b)
    if a.shape != b.shape:
        raise ValueError(f"paired comparison needs one value a seed on both sides, got {a.size} and {b.size}")
    return one_sample(a - b, level)


def against(a: Sequence[float], value: float, level: float = LEVEL) -> Difference:
    """Each seed's ``a[k] - value``: the seeds against a deterministic method's one figure."""
    return one_sample(_finite(a) - float(value), level)


def sample_std(x: Sequence[float]) -> float:
    """The sample standard deviation of the finite values (NaN with fewer than two)."""
    v = _finite(x)
    v = v[np.isfinite(v)]
    return float(v.std(ddof=1)) if v.size > 1 else float("nan")
