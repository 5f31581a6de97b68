"""Shortest and distinct alternative paths between units and targets (docs/model.md section 2, steps 4-5).

Algorithm (one scenario):

1. Each unit and target joins the corner graph: the corners it sees (segment test), then one min-plus product
   with the map's all-pairs distances gives its distance to every corner and the first corner on the way
   (equivalent to a shortest-path tree rooted at the endpoint, without a search).
2. For a pair ``(i, j)`` every corner ``v`` names one *via path*: shortest ``i -> v`` then shortest ``v -> j``,
   of length ``d_i(v) + d_j(v)``; the straight segment is one more candidate when ``i`` sees ``j``. The least
   is the shortest path (what A* on this graph returns). Candidates longer than ``max_stretch`` times it are
   dropped; equal lengths are one path; paths that visit a corner twice (a U-turn at the via corner) go, and
   so do via paths that are not shortest from the corner before ``v`` to the corner after it (a detour to a
   corner and back; every locally taut route is still found through its own corners).
3. Candidates are taken in order of length; one is kept when, for every path kept before it, at least
   ``min_distinct`` of its length lies farther than ``alt_tol_m`` from that path, measured on the geometry:
   the kept path's tolerance tube (a polyline ``2 * alt_tol_m + 1`` pixels thick) is drawn on a canvas, and
   the candidate's ``N_DISTINCT_SAMPLES`` equal pieces are tested by their midpoints (so to within a pixel, not
   on shared graph edges). The first ``L`` kept are the pair's paths, sorted by length.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from .errors import UnreachableError
import cv2

from .graph import MapGraph, round_half_up, segment_free, visible_from

N_DISTINCT_SAMPLES = 64
MAX_CANDIDATES = 400  # via paths examined per pair at most (in order of length)
_FIRST_BLOCK = 128  # candidates of every pair reconstructed together up front
_BLOCK = 64  # candidates of one pair reconstructed at a time after that
_GROUP_CANDIDATES = 8192  # first-block candidates reconstructed in one vectorised pass at most


@dataclasses.dataclass(frozen=True)
class EndpointTree:
    """The shortest-path tree of one endpoint over the corners.

    ``dist [M]`` metres; ``first [M]`` the corner the path enters the graph by; ``parent [M]`` the corner before
    each corner on its path (-1: the endpoint itself, or unreachable).
    """

    dist: np.ndarray
    first: np.ndarray
    parent: np.ndarray


def join_endpoint(graph: MapGraph, free: np.ndarray, point_px: np.ndarray, res: float) -> EndpointTree:
    m = graph.num_nodes
    vis = visible_from(free, graph.nodes, point_px)
    if vis.size == 0:
        return EndpointTree(np.full(m, np.inf), np.full(m, -1, np.int64), np.full(m, -1, np.int64))
    w = np.linalg.norm(graph.nodes[vis] - np.asarray(point_px, np.float64), axis=1) * res
    total = w[:, None] + graph.dist[vis]  # [V, M]
    best = np.argmin(total, axis=0)
    v = np.arange(m)
    first = vis[best]
    dist = total[best, v]
    parent = np.where((first == v) | ~np.isfinite(dist), -1, graph.pred[first, v]).astype(np.int64)
    return EndpointTree(dist, first, parent)


def _locally_taut(graph: MapGraph, dist_u: np.ndarray, parent_u: np.ndarray, dist_t: np.ndarray,
                  parent_t: np.ndarray, shortest: float, res: float) -> np.ndarray:
    """``[M]`` bool: the via path through corner ``v`` is a shortest path from the corner before ``v`` to the
    corner after it (to within one pixel). A via path that detours to a corner and back fails this test.
    ``dist_*``/``parent_*`` are the unit's and the target's :class:`EndpointTree` fields.
    """
    v = np.arange(graph.num_nodes)
    a, b = parent_u, parent_t  # corner before / after v; -1: the unit / the target itself
    a0, b0 = np.maximum(a, 0), np.maximum(b, 0)
    # Length of the path a -> v -> b, and the shortest a -> b.
    leg_a = np.where(a < 0, dist_u, graph.dist[a0, v])
    leg_b = np.where(b < 0, dist_t, graph.dist[v, b0])
    best = np.where(a < 0, np.where(b < 0, shortest, dist_u[b0]),
                    np.where(b < 0, dist_t[a0], graph.dist[a0, b0]))
    return best >= leg_a + leg_b - res


def _chains(parent: np.ndarray, row: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Corner sequences ``dst -> ... -> first`` up the trees ``parent[row]``: ``[C, H]`` int, -1 after the end.

    ``parent [T, M]`` stacks the trees' parent arrays; candidate ``c`` walks tree ``row[c]`` from ``dst[c]``.
    """
    out = [dst.copy()]
    cur = dst.copy()
    m = parent.shape[1]
    while m:
        cur = np.where(cur >= 0, parent[row, np.maximum(cur, 0)], -1)
        if not (cur >= 0).any():
            break
        out.append(cur)
        if len(out) > m + 1:  # pragma: no cover - guards a corrupt predecessor matrix
            raise RuntimeError("predecessor chain does not end")
    return np.stack(out, axis=1)


def _resample_midpoints(verts: np.ndarray, nvert: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Midpoints of ``n`` equal-length pieces of each polyline: ``verts [C, H, 2]`` -> ``(x, y)``, each ``[C, n]``.

    Sample ``q`` of row ``c`` lies at arc length ``s_q = total_c (q + 1/2) / n``; segment ``e`` holds the
    samples with ``cum_e <= s_q < cum_(e+1)``, so counting the samples below each vertex places them all
    without a search. (Coordinates go separately: gathers of one-dimensional arrays are much faster.)
    """
    c, h = verts.shape[:2]
    vx, vy = np.ascontiguousarray(verts[..., 0]), np.ascontiguousarray(verts[..., 1])
    dx, dy = np.diff(vx, axis=1), np.diff(vy, axis=1)  # [C, H-1]
    seglen = np.where(np.arange(h - 1)[None, :] < (nvert[:, None] - 1), np.hypot(dx, dy), 0.0)
    cum = np.zeros((c, h))
    np.cumsum(seglen, axis=1, out=cum[:, 1:])
    total = np.maximum(cum[:, -1:], 1e-12)
    below = np.clip(np.ceil(cum * (n / total) - 0.5), 0, n).astype(np.int64)  # samples with s_q < cum_e
    below[:, -1] = n
    g = np.repeat(np.arange(c * (h - 1)), np.diff(below, axis=1).ravel())  # flat segment of each sample
    gv = g + g // (h - 1)  # its first vertex: vertex e of row r is flat vertex r * h + e
    s_q = (total * ((np.arange(n) + 0.5) / n)[None, :]).ravel()
    t = np.clip((s_q - cum.ravel()[gv]) / np.maximum(seglen.ravel()[g], 1e-12), 0.0, 1.0)
    x = vx.ravel()[gv] + dx.ravel()[g] * t
    y = vy.ravel()[gv] + dy.ravel()[g] * t
    return x.reshape(c, n), y.reshape(c, n)


@dataclasses.dataclass(frozen=True)
class PairPaths:
    """The paths of one unit-target pair, sorted by length: lists of ``[P, 2]`` pixel vertex arrays."""

    vertices: list[np.ndarray]
    lengths: np.ndarray  # [len(vertices)] metres


@dataclasses.dataclass(frozen=True)
class _Trees:
    """The endpoint trees of one scenario, stacked: ``dist/parent [N, M]`` of the units and ``[K, M]`` of the
    targets, and the endpoints' pixel positions ``[N, 2]`` / ``[K, 2]``."""

    dist_u: np.ndarray
    parent_u: np.ndarray
    dist_t: np.ndarray
    parent_t: np.ndarray
    unit_px: np.ndarray
    target_px: np.ndarray


def _via_polylines(graph: MapGraph, trees: _Trees, unit: np.ndarray, target: np.ndarray, via: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vertices of the via paths of pairs ``(unit[c], target[c])`` through corners ``via [C]`` (``-1``: the
    straight segment).

    Returns ``verts [C, H, 2]`` pixels (padded by repeating the target), ``nvert [C]``, and ``simple [C]``
    (False where the path visits a corner twice).
    """
    c = len(via)
    is_via = via >= 0
    head = _chains(trees.parent_u, unit, via)[:, ::-1]  # padding, then first_u(v) ... v
    tail = _chains(trees.parent_t, target, via)[:, 1:]  # after v ... first_t(v), then padding
    n_head = np.where(is_via, (head >= 0).sum(axis=1), 0)
    ncorner = n_head + np.where(is_via, (tail >= 0).sum(axis=1), 0)
    seq = np.concatenate([head, tail], axis=1)  # [C, H'] corners between two runs of padding
    width = seq.shape[1]
    # Compact: shift each row left past its leading padding; what lies beyond the corners becomes padding.
    shift = head.shape[1] - n_head
    pos = np.arange(width)[None, :]
    seq = np.take_along_axis(seq, np.minimum(pos + shift[:, None], width - 1), axis=1)
    seq[pos >= ncorner[:, None]] = -1
    seq = seq[:, :max(int(ncorner.max(initial=0)), 1)]  # drop columns that are padding in every row
    srt = np.sort(np.where(seq >= 0, seq, -1 - np.arange(seq.shape[1])[None, :]), axis=1)
    simple = ~((srt[:, 1:] == srt[:, :-1]) & (srt[:, 1:] >= 0)).any(axis=1)
    h = seq.shape[1] + 2
    verts = np.empty((c, h, 2))
    verts[:] = trees.target_px[target][:, None, :]
    verts[:, 0] = trees.unit_px[unit]
    inside = seq >= 0
    verts[:, 1:-1][inside] = graph.nodes[seq[inside]]
    return verts, ncorner + 2, simple


def _reconstruct(graph: MapGraph, shape: tuple[int, int], trees: _Trees, unit: np.ndarray, target: np.ndarray,
                 via: np.ndarray) -> tuple[np.ndarray, ...]:
    """:func:`_via_polylines` plus the flat pixel index of each candidate's ``N_DISTINCT_SAMPLES`` sample
    points: ``(verts [C, H, 2], nvert [C], simple [C], lin [C, N_DISTINCT_SAMPLES])``."""
    verts, nvert, simple = _via_polylines(graph, trees, unit, target, via)
    x, y = _resample_midpoints(verts, nvert, N_DISTINCT_SAMPLES)
    col = np.clip(round_half_up(x), 0, shape[1] - 1)
    row = np.clip(round_half_up(y), 0, shape[0] - 1)
    return verts, nvert, simple, row * shape[1] + col


class _Tubes:
    """Tolerance tubes of kept paths, drawn on reused ``uint8`` canvases of the map's shape.

    Kept path ``q`` of the pair being built is drawn on canvas ``q`` with the pair's own *tag*; a pixel lies in
    that tube exactly when canvas ``q`` holds the tag there. Tubes of earlier pairs (older tags) never need
    erasing; the canvases are cleared only when the 255 tags run out. (OpenCV draws thick lines on ``uint8``
    about three times faster than on ``uint16``.)
    """

    def __init__(self) -> None:
        self.canvases: list[np.ndarray] = []
        self.tag = 0

    def new_pair(self, shape: tuple[int, int]) -> int:
        if self.canvases and self.canvases[0].shape != shape:
            self.canvases.clear()
        self.tag += 1
        if self.tag > np.iinfo(np.uint8).max:
            for cv in self.canvases:
                cv[:] = 0
            self.tag = 1
        return self.tag

    def canvas(self, q: int, shape: tuple[int, int]) -> np.ndarray:
        while len(self.canvases) <= q:
            self.canvases.append(np.zeros(shape, np.uint8))
        return self.canvases[q]


_TUBES = _Tubes()


@dataclasses.dataclass(frozen=True)
class _Candidates:
    """One pair's via-path candidates in order of length: ``via [C]`` corner (-1 straight), ``length [C]`` m."""

    via: np.ndarray
    length: np.ndarray


def _pair_candidates(graph: MapGraph, trees: _Trees, i: int, j: int, direct: bool, res: float,
                     max_stretch: float) -> _Candidates:
    unit_px, target_px = trees.unit_px[i], trees.target_px[j]
    via_len = trees.dist_u[i] + trees.dist_t[j]  # [M]
    direct_len = float(np.linalg.norm(target_px - unit_px) * res) if direct else np.inf
    shortest = min(direct_len, float(via_len.min(initial=np.inf)))
    if not np.isfinite(shortest):
        return _Candidates(np.zeros(0, np.int64), np.zeros(0))
    bound = max_stretch * shortest * (1 + 1e-9) + 1e-9
    taut = _locally_taut(graph, trees.dist_u[i], trees.parent_u[i], trees.dist_t[j], trees.parent_t[j], shortest,
                         res)
    cand = np.flatnonzero((via_len <= bound) & taut)
    lengths = via_len[cand]
    if direct:
        cand, lengths = np.append(cand, -1), np.append(lengths, direct_len)
    order = np.argsort(lengths, kind="stable")
    cand, lengths = cand[order], lengths[order]
    # Equal lengths (to a micrometre) are the same path reached through another of its corners.
    _, first = np.unique(np.round(lengths, 6), return_index=True)
    first = np.sort(first)[:MAX_CANDIDATES]
    return _Candidates(cand[first], lengths[first])


def _select_distinct(graph: MapGraph, shape: tuple[int, int], trees: _Trees, i: int, j: int, cand: _Candidates,
                     first_block: tuple[np.ndarray, ...], num_paths: int, tube: int,
                     max_near: int) -> PairPaths:
    """Step 3 of the module docstring for one pair: keep candidates in order of length while they are distinct
    from every path kept before them. ``first_block`` holds the reconstructed first candidates (see
    :func:`_reconstruct`); later blocks are reconstructed here when needed."""
    tag = _TUBES.new_pair(shape)
    kept_verts: list[np.ndarray] = []
    kept_len: list[float] = []
    start, block = 0, first_block
    while start < len(cand.via):
        verts, nvert, simple, lin = block
        ok = simple.copy()
        for q in range(len(kept_verts)):  # tubes kept in earlier blocks
            ok &= (_TUBES.canvas(q, shape).reshape(-1)[lin] == tag).sum(axis=1, dtype=np.int32) <= max_near
        for c in range(len(verts)):
            if not ok[c]:
                continue
            kept_verts.append(verts[c, :nvert[c]])
            kept_len.append(float(cand.length[start + c]))
            if len(kept_verts) == num_paths:
                return PairPaths(kept_verts, np.asarray(kept_len))
            canvas = _TUBES.canvas(len(kept_verts) - 1, shape)
            cv2.polylines(canvas, [round_half_up(kept_verts[-1]).astype(np.int32)], False, tag, thickness=tube,
                          lineType=cv2.LINE_8)
            rest = np.flatnonzero(ok[c + 1:]) + c + 1
            ok[rest] = (canvas.reshape(-1)[lin[rest]] == tag).sum(axis=1, dtype=np.int32) <= max_near
        start += len(verts)
        if start < len(cand.via):
            via = cand.via[start:start + _BLOCK]
            block = _reconstruct(graph, shape, trees, np.full(len(via), i), np.full(len(via), j), via)
    return PairPaths(kept_verts, np.asarray(kept_len))


def scenario_paths(graph: MapGraph, free: np.ndarray, res: float, unit_px: np.ndarray, target_px: np.ndarray,
                   num_paths: int, alt_tol_m: float, max_stretch: float = 2.0,
                   min_distinct: float = 0.1, allow_unreachable: bool = False) -> list[list[PairPaths]]:
    """All pairs of one scenario: ``result[i][j]`` holds unit ``i``'s paths to target ``j``.

    The first ``_FIRST_BLOCK`` candidates of every pair are reconstructed together, in vectorised passes
    over groups of pairs (at most ``_GROUP_CANDIDATES`` candidates a pass); the selection runs pair by pair.
    ``allow_unreachable``: a pair with no path gets none (its ``path_valid`` is false) instead of an error.

    Raises:
        UnreachableError: naming the first pair with no path at all (unless ``allow_unreachable``).
    """
    n, k = len(unit_px), len(target_px)
    unit_px = np.asarray(unit_px, np.float64).reshape(n, 2)
    target_px = np.asarray(target_px, np.float64).reshape(k, 2)
    tu = [join_endpoint(graph, free, p, res) for p in unit_px]
    tt = [join_endpoint(graph, free, p, res) for p in target_px]
    m = graph.num_nodes
    trees = _Trees(dist_u=np.stack([t.dist for t in tu]).reshape(n, m),
                   parent_u=np.stack([t.parent for t in tu]).reshape(n, m),
                   dist_t=np.stack([t.dist for t in tt]).reshape(k, m),
                   parent_t=np.stack([t.parent for t in tt]).reshape(k, m), unit_px=unit_px, target_px=target_px)
    ii, jj = np.meshgrid(np.arange(n), np.arange(k), indexing="ij")
    direct = segment_free(free, unit_px[ii.ravel()], target_px[jj.ravel()]).reshape(n, k)
    cands = [[_pair_candidates(graph, trees, i, j, bool(direct[i, j]), res, max_stretch) for j in range(k)]
             for i in range(n)]
    found: dict[int, PairPaths] = {}
    for i in range(n):
        for j in range(k):
            if len(cands[i][j].via) == 0:
                if not allow_unreachable:
                    raise UnreachableError(f"target {j} is unreachable from unit {i}: no collision-free path "
                                           f"joins them on this map")
                found[i * k + j] = PairPaths([], np.zeros(0))
    tube = 2 * int(round(alt_tol_m / res)) + 1
    max_near = int(np.floor(N_DISTINCT_SAMPLES * (1.0 - min_distinct) + 1e-9))
    # The first block of every pair, reconstructed together, a group of pairs at a time (bounded memory).
    per_group = max(1, _GROUP_CANDIDATES // _FIRST_BLOCK)
    for g0 in range(0, n * k, per_group):
        group = [p for p in range(g0, min(g0 + per_group, n * k)) if p not in found]
        if not group:
            continue
        heads = [cands[p // k][p % k].via[:_FIRST_BLOCK] for p in group]
        sizes = np.array([len(h) for h in heads])
        pair_i = np.repeat([p // k for p in group], sizes)
        pair_j = np.repeat([p % k for p in group], sizes)
        verts, nvert, simple, lin = _reconstruct(graph, free.shape, trees, pair_i, pair_j, np.concatenate(heads))
        bounds = np.concatenate([[0], np.cumsum(sizes)])
        for q, p in enumerate(group):
            sl = slice(bounds[q], bounds[q + 1])
            width = int(nvert[sl].max())  # trim the padding the other pairs needed
            first = (verts[sl, :width], nvert[sl], simple[sl], lin[sl])
            found[p] = _select_distinct(graph, free.shape, trees, p // k, p % k, cands[p // k][p % k], first,
                                        num_paths, tube, max_near)
    out = [[found[i * k + j] for j in range(k)] for i in range(n)]
    return out
