"""Drawing scenarios, plans and learning curves as PNG files (matplotlib, no display needed)."""
from __future__ import annotations

import io
import os
from typing import Mapping, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from wta_jax.io import atomic_write_bytes, entity_ids  # noqa: E402
from wta_jax.params import TYPE_NAMES  # noqa: E402

TYPE_MARKERS = {0: ("*", "command (zh)"), 1: ("s", "logistics (hq)"), 2: ("D", "armored (zj)"),
                3: ("^", "support (bz)")}


def save_figure(fig, out: str, dpi: int = 130) -> str:
    """Write ``fig`` as the PNG ``out`` (its folder made; a temporary file, then renamed), close it, return ``out``."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    folder = os.path.dirname(out)
    if folder:
        os.makedirs(folder, exist_ok=True)
    atomic_write_bytes(out, buf.getvalue())
    return out


def _map_extent(data: Mapping[str, np.ndarray]) -> tuple[float, float, float, float]:
    img = data["map_image"]
    ox, oy = (float(v) for v in data["map_origin"])
    res = float(data["map_res"])
    h, w = img.shape
    return ox - res / 2, ox + (w - 0.5) * res, oy - (h - 0.5) * res, oy + res / 2


def render_scenario(data: Mapping[str, np.ndarray], index: int, out: str,
                    plan: Mapping[str, Sequence[int]] | None = None, candidates: bool = True,
                    title: str | None = None) -> None:
    """Map, units (by type), targets (by firepower), candidate paths faint, and a plan's chosen paths."""
    s = data["path_valid"].shape[0]
    if not 0 <= index < s:
        raise ValueError(f"scenario index {index} out of range 0..{s - 1}")
    fig, ax = plt.subplots(figsize=(7.5, 9))
    if "map_image" in data:
        ax.imshow(data["map_image"], cmap="gray", vmin=0, vmax=255, extent=_map_extent(data), interpolation="nearest")
    upos, tpos = data["unit_pos"][index], data["target_pos"][index]
    utype, fp = data["unit_type"][index], data["target_fp"][index]
    valid, xy = data["path_valid"][index], data["path_xy"][index]
    n, k, l = valid.shape
    cmap = plt.get_cmap("tab10" if k <= 10 else "tab20")
    if candidates:
        for i in range(n):
            for j in range(k):
                for q in range(l):
                    if valid[i, j, q]:
                        p = xy[i, j, q]
                        p = p[~np.isnan(p[:, 0])]
                        ax.plot(p[:, 0], p[:, 1], color="tab:blue", lw=0.4, alpha=0.12)
    reserve = []
    if plan is not None:
        for i, (tj, q) in enumerate(zip(plan["target"], plan["path"])):
            if tj < 0:
                reserve.append(i)
                continue
            p = xy[i, tj, q]
            p = p[~np.isnan(p[:, 0])]
            ax.plot(p[:, 0], p[:, 1], color=cmap(tj % cmap.N), lw=2.2, alpha=0.9)
    for t, (marker, label) in TYPE_MARKERS.items():
        sel = np.flatnonzero(utype == t)
        if sel.size:
            ax.scatter(upos[sel, 0], upos[sel, 1], marker=marker, s=70, c="tab:green", edgecolors="k", zorder=5,
                       label=label)
    if reserve:
        ax.scatter(upos[reserve, 0], upos[reserve, 1], marker="o", s=220, facecolors="none", edgecolors="tab:orange",
                   linewidths=2, zorder=6, label="reserve")
    unit_ids, target_ids = entity_ids(data, index)
    for i in range(n):
        ax.annotate(unit_ids[i] if "unit_ids" in data else str(i), upos[i], textcoords="offset points", xytext=(5, 5), fontsize=7, zorder=7)
    sizes = 60 + 60 * fp / fp.max()
    ax.scatter(tpos[:, 0], tpos[:, 1], s=sizes, c=[cmap(j % cmap.N) for j in range(k)], marker="X",
               edgecolors="k", zorder=5, label="target (size: firepower)")
    for j in range(k):
        ax.annotate(f"{target_ids[j]} Zs={fp[j]:.1f}", tpos[j], textcoords="offset points", xytext=(6, -10), fontsize=7,
                    color="darkred", zorder=7)
    day = "day" if int(data["day"][index]) == 1 else "night"
    ax.set_title(title or f"scenario {index}: {n} units, {k} targets, {l} paths per pair, {day}")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal")
    ax.ticklabel_format(useOffset=False, style="plain")
    ax.tick_params(labelsize=7)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, framealpha=0.9)
    save_figure(fig, out)


def render_curves(rows: Sequence[Mapping[str, float]], out: str, keys: Sequence[str] = ("mean_return",
                  "feasible_share", "entropy"), title: str = "learning curve") -> None:
    """Per-update metrics (one dict per update) as stacked line plots against env steps.

    Costs and losses (positive, falling by orders of magnitude) are drawn on a log scale, so that the slow
    late improvement is visible next to the fast start.
    """
    keys = [k for k in keys if rows and k in rows[0]]
    fig, axes = plt.subplots(len(keys), 1, figsize=(7, 2.2 * max(len(keys), 1)), sharex=True, squeeze=False)
    x = [r.get("env_steps", i) for i, r in enumerate(rows)]
    for ax, key in zip(axes[:, 0], keys):
        y = [r[key] for r in rows]
        ax.plot(x, y, lw=1.2)
        if key.endswith(("_J", "_loss")) and min(y) > 0:
            ax.set_yscale("log")
        ax.set_ylabel(key)
        ax.grid(alpha=0.3, which="both")
    axes[-1, 0].set_xlabel("env steps")
    axes[0, 0].set_title(title)
    save_figure(fig, out)


def render_diagnostics(rows: Sequence[Mapping[str, float]], out: str, title: str = "plasticity diagnostics") -> None:
    """The plasticity diagnostics of a run (:mod:`wta_jax.agents.diagnostics`) against env steps: dormant
    share per layer, the GRU's saturated share and the effective ranks, parameter norms per group, and the
    change per update with the gradient norm (log scale)."""
    if not rows:
        return
    x = [r.get("env_steps", i) for i, r in enumerate(rows)]
    cols = list(rows[0])
    panels = [("dormant share", [c for c in cols if c.startswith("dormant_")], False),
              ("effective rank", [c for c in cols if c.startswith("srank_")], False),
              ("saturated share", [c for c in cols if c.startswith("saturated_")], False),
              ("parameter norm", [c for c in cols if c.startswith("norm_")], False),
              ("change per update, gradient norm", [c for c in cols if c.startswith("change_")] + ["grad_norm"],
               True)]
    panels = [p for p in panels if p[1] and all(k in rows[0] for k in p[1])]
    fig, axes = plt.subplots(len(panels), 1, figsize=(7, 2.4 * len(panels)), sharex=True, squeeze=False)
    for ax, (label, keys, log) in zip(axes[:, 0], panels):
        for k in keys:
            ax.plot(x, [r[k] for r in rows], lw=1.1, label=k.split("_", 1)[1] if k != "grad_norm" else k)
        if log and min(min(r[k] for r in rows) for k in keys) > 0:
            ax.set_yscale("log")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7, ncol=4, loc="best")
    axes[-1, 0].set_xlabel("env steps")
    axes[0, 0].set_title(title)
    save_figure(fig, out)


__all__ = ["render_scenario", "render_curves", "render_diagnostics", "TYPE_NAMES"]
