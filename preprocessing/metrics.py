"""Base metrics of every path (docs/model.md section 2, step 6): ``dis``, ``cong``, ``exposed``, ``danger``.

Each segment of a path is sampled at the midpoints of ``n = ceil(length / res_m)`` equal pieces, so each
sample stands for at most ``res_m`` metres of the path. Line of sight comes from one viewshed per target, computed
by a polar warp: the undilated buildings around the target are warped to (angle, radius), a ray is visible up to its
first building (the first wall along each ray), and the result is warped back. Range is tested exactly on the
sample's distance.
"""
from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from .graph import round_half_up


@dataclasses.dataclass(frozen=True)
class Viewshed:
    visible: np.ndarray  # [2R+1, 2R+1] bool, window centred on the target
    col0: int  # pixel column of the window's left edge
    row0: int  # pixel row of the window's top edge
    center: np.ndarray  # [2] float pixel position of the target


def viewshed(buildings: np.ndarray, center_px: np.ndarray, radius_px: int) -> Viewshed:
    """Pixels visible from ``center_px`` through undilated ``buildings [H, W] bool`` within ``radius_px``."""
    h, w = buildings.shape
    r = int(radius_px)
    c, rr = (int(v) for v in round_half_up(center_px))
    size = 2 * r + 1
    crop = np.ones((size, size), np.uint8)  # off-map counts as a building
    sc0, sr0 = max(c - r, 0), max(rr - r, 0)
    sc1, sr1 = min(c + r + 1, w), min(rr + r + 1, h)
    crop[sr0 - (rr - r):sr1 - (rr - r), sc0 - (c - r):sc1 - (c - r)] = buildings[sr0:sr1, sc0:sc1]
    n_rad = 2 * r + 1
    n_ang = int(np.ceil(2 * np.pi * r)) + 8  # one ray per pixel of arc at the full radius
    polar = cv2.warpPolar(crop, (n_rad, n_ang), (float(r), float(r)), float(r),
                          cv2.INTER_NEAREST | cv2.WARP_POLAR_LINEAR | cv2.WARP_FILL_OUTLIERS)
    wall = polar > 0
    first_wall = np.where(wall.any(axis=1), np.argmax(wall, axis=1), n_rad)  # [n_ang] radius of the first wall
    vis_polar = (np.arange(n_rad)[None, :] < first_wall[:, None]).view(np.uint8)  # 1: visible
    back = cv2.warpPolar(vis_polar, (size, size), (float(r), float(r)), float(r),
                         cv2.INTER_NEAREST | cv2.WARP_POLAR_LINEAR | cv2.WARP_INVERSE_MAP | cv2.WARP_FILL_OUTLIERS)
    visible = (back > 0) & (crop == 0)
    visible[r, r] = crop[r, r] == 0
    return Viewshed(visible=visible, col0=c - r, row0=rr - r, center=np.asarray(center_px, np.float64))


def sample_segments(a: np.ndarray, b: np.ndarray, res: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sample segments ``a[e] -> b[e]`` (pixels) at the midpoints of ``n_e = ceil(len_e / res)`` equal pieces.

    Returns ``points [S, 2]`` pixels, ``owner [S]`` segment index, ``piece_m [E]`` metres per sample.
    """
    seg_len_m = np.linalg.norm(b - a, axis=1) * res
    n = np.maximum(np.ceil(seg_len_m / res - 1e-9), 1).astype(np.int64)
    owner = np.repeat(np.arange(len(a)), n)
    start = np.concatenate([[0], np.cumsum(n)[:-1]])
    t = (np.arange(owner.size) - start[owner] + 0.5) / n[owner]
    points = a[owner] + (b - a)[owner] * t[:, None]
    return points, owner, seg_len_m / n


def _unique_rows(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``np.unique(x, axis=0, return_inverse=True)`` for ``[S, 4]`` rows; integral rows go by one int64 key."""
    xi = np.round(x).astype(np.int64)
    if len(x) and np.array_equal(xi, x) and xi.min() >= 0 and xi.max() < (1 << 15):
        key = ((xi[:, 0] << 15 | xi[:, 1]) << 15 | xi[:, 2]) << 15 | xi[:, 3]
        _, first, inverse = np.unique(key, return_index=True, return_inverse=True)
        return x[first], inverse.ravel()
    uniq, inverse = np.unique(x, axis=0, return_inverse=True)
    return uniq, inverse.ravel()


def path_metrics(paths: list[np.ndarray], clearance_m: np.ndarray, sheds: list[Viewshed], target_fp: np.ndarray,
                 res: float, los_range_m: float, w_ref_m: float) -> dict[str, np.ndarray]:
    """``dis``, ``cong``, ``exposed``, ``danger`` of each path (pixel vertex arrays). Each ``[len(paths)]``.

    Paths share most of their segments (they are built from the same corner graph), so each distinct segment
    is sampled once and a path's figures are sums over its segments.
    """
    seg_a = np.concatenate([p[:-1] for p in paths]).astype(np.float64)
    seg_b = np.concatenate([p[1:] for p in paths]).astype(np.float64)
    seg_path = np.repeat(np.arange(len(paths)), [len(p) - 1 for p in paths])
    # Undirected segment identity: the midpoint samples of a segment and of its reverse coincide.
    swap = (seg_a[:, 0] > seg_b[:, 0]) | ((seg_a[:, 0] == seg_b[:, 0]) & (seg_a[:, 1] > seg_b[:, 1]))
    lo = np.where(swap[:, None], seg_b, seg_a)
    hi = np.where(swap[:, None], seg_a, seg_b)
    uniq, inverse = _unique_rows(np.concatenate([lo, hi], axis=1))
    points, owner, piece_m = sample_segments(uniq[:, :2], uniq[:, 2:], res)
    h, w = clearance_m.shape
    pix = round_half_up(points)
    c = np.clip(pix[:, 0], 0, w - 1)
    r = np.clip(pix[:, 1], 0, h - 1)
    cong_s = np.maximum(0.0, 1.0 - clearance_m[r, c] / w_ref_m)
    weight = np.asarray(target_fp, np.float64) / np.mean(target_fp)
    threat = np.zeros(len(points))
    seen = np.zeros(len(points), bool)
    range2 = (los_range_m / res) ** 2
    for shed, wgt in zip(sheds, weight):
        size = shed.visible.shape[0]
        lc, lr = pix[:, 0] - shed.col0, pix[:, 1] - shed.row0
        near = np.flatnonzero((lc >= 0) & (lc < size) & (lr >= 0) & (lr < size))
        dx, dy = points[near, 0] - shed.center[0], points[near, 1] - shed.center[1]
        near = near[dx * dx + dy * dy <= range2]
        vis = np.zeros(len(points), bool)
        vis[near] = shed.visible[lr[near], lc[near]]
        seen |= vis
        threat += vis * wgt
    u = len(uniq)
    seg_n = np.bincount(owner, minlength=u).astype(np.float64)
    seg_cong = np.bincount(owner, weights=cong_s, minlength=u)
    seg_seen = np.bincount(owner, weights=seen, minlength=u)
    seg_threat = np.bincount(owner, weights=threat * seen, minlength=u)
    seg_len = np.linalg.norm(uniq[:, 2:] - uniq[:, :2], axis=1) * res
    m = len(paths)

    def per_path(x: np.ndarray) -> np.ndarray:
        return np.bincount(seg_path, weights=x[inverse], minlength=m)

    n_samples, exposed_n = per_path(seg_n), per_path(seg_seen)
    return {
        "dis": per_path(seg_len),
        "cong": per_path(seg_cong) / np.maximum(n_samples, 1),
        "exposed": per_path(seg_seen * piece_m),
        "danger": np.where(exposed_n > 0, per_path(seg_threat) / np.maximum(exposed_n, 1), 0.0),
    }
