"""Reading and writing the project's files: scenario sets (docs/model.md section 7), plans (JSON), run records.

Every writer writes to a temporary file beside the target and renames it, so a crash never leaves a
half-written file where a good one was.
"""
from __future__ import annotations

import json
import os
from typing import Any, Mapping, Sequence

import numpy as np

from wta_jax.preprocessing.fileio import atomic_write_bytes as _atomic_write_bytes
from wta_jax.preprocessing.fileio import read_json
from wta_jax.params import Params

SET_KEYS = ("unit_type", "unit_pos", "target_pos", "target_fp", "day", "path_valid", "dis", "cong", "exposed",
            "danger", "path_xy", "params_json")
METRIC_KEYS = ("dis", "cong", "exposed", "danger")


class WtaFileError(ValueError):
    """A file that is missing, unreadable, or not of the expected form; the message names the problem."""


def file_sha256(path: str) -> str:
    """The SHA-256 of a file's bytes, hex (what caches are keyed by)."""
    import hashlib

    with open(path, "rb") as fh:
        return hashlib.sha256(fh.read()).hexdigest()


def atomic_write_bytes(path: str, data: bytes) -> None:
    try:
        _atomic_write_bytes(path, data)
    except FileNotFoundError as exc:
        raise WtaFileError(str(exc)) from exc


def atomic_write_text(path: str, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def load_set(path: str) -> dict[str, np.ndarray]:
    """Load and check a scenario set: every key of section 7, consistent shapes ``S, N, K, L``."""
    if not os.path.exists(path):
        raise WtaFileError(f"scenario set {path} does not exist")
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError) as exc:
        raise WtaFileError(f"cannot read scenario set {path}: {exc}") from exc
    missing = [k for k in SET_KEYS if k not in data]
    if missing:
        raise WtaFileError(f"scenario set {path} lacks the keys {missing}")
    check_set_shapes(data, path)
    return data


def set_sizes(data: Mapping[str, np.ndarray]) -> tuple[int, int, int, int]:
    s, n, k, l = data["path_valid"].shape
    return s, n, k, l


def check_set_shapes(data: Mapping[str, np.ndarray], where: str = "scenario set") -> None:
    pv = np.asarray(data["path_valid"])
    if pv.ndim != 4:
        raise WtaFileError(f"{where}: path_valid must be [S, N, K, L], got shape {pv.shape}")
    s, n, k, l = pv.shape
    expect = {"unit_type": (s, n), "unit_pos": (s, n, 2), "target_pos": (s, k, 2), "target_fp": (s, k),
              "day": (s,), **{m: (s, n, k, l) for m in METRIC_KEYS}}
    for key, shape in expect.items():
        got = np.asarray(data[key]).shape
        if got != shape:
            raise WtaFileError(f"{where}: {key} has shape {got}, expected {shape} (S={s}, N={n}, K={k}, L={l})")
    xy = np.asarray(data["path_xy"])
    if xy.ndim != 6 or xy.shape[:4] != (s, n, k, l) or xy.shape[5] != 2:
        raise WtaFileError(f"{where}: path_xy has shape {xy.shape}, expected [{s}, {n}, {k}, {l}, P, 2]")
    ut = np.asarray(data["unit_type"])
    if ut.size and (ut.min() < 0 or ut.max() > 3):
        raise WtaFileError(f"{where}: unit_type must hold 0..3 (zh, hq, zj, bz)")
    if np.any(np.asarray(data["target_fp"]) <= 0):
        raise WtaFileError(f"{where}: target_fp must be positive")


def set_params(data: Mapping[str, np.ndarray]) -> Params:
    return Params.from_json(str(np.asarray(data["params_json"])))


def entity_ids(data: Mapping[str, np.ndarray], index: int) -> tuple[list[str], list[str]]:
    """The units' and targets' names of scenario ``index``: the set's ``unit_ids`` / ``target_ids`` where it
    has them (sets made from a forces file), else ``u0, u1, ...`` and ``T0, T1, ...``."""
    _, n, k, _ = np.asarray(data["path_valid"]).shape
    units = [str(x) for x in data["unit_ids"][index]] if "unit_ids" in data else [f"u{i}" for i in range(n)]
    targets = [str(x) for x in data["target_ids"][index]] if "target_ids" in data else [f"T{j}" for j in range(k)]
    return units, targets


def load_plans(path: str) -> list[dict[str, list[int]]]:
    doc = read_json(path, "plan file", WtaFileError)
    plans = doc if isinstance(doc, list) else [doc]
    for s, p in enumerate(plans):
        if not isinstance(p, dict) or "target" not in p or "path" not in p:
            raise WtaFileError(f"plan {s} in {path} must be an object with 'target' and 'path' lists")
    return plans


def plans_to_arrays(plans: Sequence[Mapping[str, Sequence[int]]], data: Mapping[str, np.ndarray]
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Check plans against a set and return ``target [S, N]``, ``path [S, N]`` int arrays (-1 = reserve).

    Raises:
        WtaFileError: naming the scenario and unit of the first bad entry.
    """
    s, n, k, l = set_sizes(data)
    if len(plans) != s:
        raise WtaFileError(f"{len(plans)} plans for a set of {s} scenarios (one plan per scenario, in order)")
    target = np.full((s, n), -1, np.int32)
    path = np.zeros((s, n), np.int32)
    valid = np.asarray(data["path_valid"])
    for si, p in enumerate(plans):
        t, q = list(p["target"]), list(p["path"])
        if len(t) != n or len(q) != n:
            raise WtaFileError(f"scenario {si}: plan has {len(t)} targets and {len(q)} paths for {n} units")
        for i in range(n):
            ti, qi = t[i], q[i]
            if not isinstance(ti, (int, np.integer)) or not isinstance(qi, (int, np.integer)):
                raise WtaFileError(f"scenario {si}, unit {i}: target and path must be integers")
            if ti == -1:
                continue
            if not 0 <= ti < k:
                raise WtaFileError(f"scenario {si}, unit {i}: target {ti} out of range 0..{k - 1} (or -1)")
            if not 0 <= qi < l:
                raise WtaFileError(f"scenario {si}, unit {i}: path {qi} out of range 0..{l - 1}")
            if not valid[si, i, ti, qi]:
                raise WtaFileError(f"scenario {si}, unit {i}: path {qi} to target {ti} does not exist")
            target[si, i], path[si, i] = ti, qi
    return target, path


def arrays_to_plans(target: np.ndarray, path: np.ndarray) -> list[dict[str, list[int]]]:
    target, path = np.asarray(target), np.asarray(path)
    return [{"target": [int(x) for x in t], "path": [int(x) if tx >= 0 else 0 for x, tx in zip(p, t)]}
            for t, p in zip(target, path)]


def write_plans(path: str, plans: list[dict[str, Any]]) -> None:
    atomic_write_text(path, json.dumps(plans) + "\n")
