"""The parameter record of docs/model.md section 1: every constant of the model, with its default.

The record is a frozen dataclass. It travels inside every scenario set as the JSON string ``params_json``
(docs/model.md section 7), so a set always says which constants made it. This module imports only the standard
library: preprocessing receives the record as a plain dict (``Params().to_dict()``) and never imports
``wta_jax``.

Example:
    >>> p = Params(lam=20.0)
    >>> Params.from_json(p.to_json()) == p
    True
    >>> p.atk
    (2.0, 1.0, 5.0, 2.0)
"""
from __future__ import annotations

import dataclasses
import json
import math
from typing import Any, Mapping

# Unit types, in the order docs/model.md section 1 indexes every per-type constant.
ZH, HQ, ZJ, BZ = 0, 1, 2, 3
TYPE_NAMES = ("zh", "hq", "zj", "bz")


@dataclasses.dataclass(frozen=True)
class Params:
    # Per-type constants, indexed [zh, hq, zj, bz].
    atk: tuple[float, ...] = (2.0, 1.0, 5.0, 2.0)  # offensive firepower Z_i
    dfn: tuple[float, ...] = (2.0, 1.0, 4.0, 2.0)  # defensive capability Df_i
    imp: tuple[float, ...] = (0.0, 2.0, 3.0, 2.0)  # priority Im_i (imp[0] unused: see imp_zh_*)
    imp_zh_day: float = 4.0
    imp_zh_night: float = 6.0
    speed: tuple[float, ...] = (6.0, 5.0, 4.0, 6.0)  # m/s
    supply: tuple[float, ...] = (1.6, 2.0, 1.3, 1.6)  # supply-radius factor rho
    # Map processing.
    res_m: float = 1.0  # metres per pixel
    inflate_m: float = 2.0  # obstacle dilation for motion
    los_range_m: float = 150.0
    w_ref_m: float = 8.0  # congestion reference width
    alt_tol_m: float = 5.0  # distinctness tolerance of alternative paths
    # Constraint models.
    l0_m: float = 100.0
    d0_m: float = 100.0
    t_th_min: float = 5.0
    k1: float = 0.05
    k2: float = 0.1
    dni_night: float = 0.8
    bz_gain: float = 0.2
    hq_gain: float = 0.15
    zh_gain: float = 0.25
    z_min: float = 1.0
    z_max: float = 3.0
    eta: float = 0.5
    lam: float = 10.0
    beta: tuple[float, ...] = (0.25, 0.25, 0.25, 0.25)

    def __post_init__(self):
        for name in ("atk", "dfn", "imp", "speed", "supply"):
            value = tuple(float(v) for v in getattr(self, name))
            if len(value) != 4:
                raise ValueError(f"Params.{name} needs 4 values [zh, hq, zj, bz], got {len(value)}")
            object.__setattr__(self, name, value)
        beta = tuple(float(v) for v in self.beta)
        if len(beta) != 4:
            raise ValueError(f"Params.beta needs 4 weights, got {len(beta)}")
        object.__setattr__(self, "beta", beta)
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            values = value if isinstance(value, tuple) else (value,)
            if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in values):
                raise ValueError(f"Params.{f.name} must be a finite number (or 4 of them), got {value!r}")
        if min(self.speed) <= 0 or min(self.dfn) <= 0:
            raise ValueError("Params.speed and Params.dfn must be positive")
        if self.res_m <= 0:
            raise ValueError("Params.res_m must be positive")

    def to_dict(self) -> dict[str, Any]:
        return {f.name: (list(v) if isinstance(v := getattr(self, f.name), tuple) else v)
                for f in dataclasses.fields(self)}

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "Params":
        """Build from a dict; keys that are not constants (a recorded projection, say) are ignored."""
        names = {f.name for f in dataclasses.fields(cls)}
        kwargs = {k: (tuple(v) if isinstance(v, list) else v) for k, v in d.items() if k in names}
        return cls(**kwargs)

    @classmethod
    def from_json(cls, text: str) -> "Params":
        return cls.from_dict(json.loads(text))
