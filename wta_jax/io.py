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


# Keys a set may hold beside SET_KEYS: provenance (preprocessing.scenarios.provenance), the staging disc of the
# drawn families, the entities' names of a forces file, and the padding masks of sets padded together.
EXTRA_KEYS = {"map_name": "U", "map_source": "U", "map_image": "u", "map_origin": "f", "map_res": "f",
              "meta_json": "U", "staging_center": "f", "unit_ids": "U", "target_ids": "U", "unit_mask": "b",
              "target_mask": "b"}
# The kind of each key's dtype: f float, i integer, b bool, U text (numpy's dtype.kind; "f" admits integers too).
KEY_KINDS = {"unit_type": "i", "unit_pos": "f", "target_pos": "f", "target_fp": "f", "day": "i", "path_valid": "b",
             "dis": "f", "cong": "f", "exposed": "f", "danger": "f", "path_xy": "f", "params_json": "U"}
ZIP_MAGIC = b"PK\x03\x04"


def check_output(path: str, what: str = "output") -> None:
    """That ``path`` can be written (its folder exists, it is not a folder), checked before any work."""
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise WtaFileError(f"cannot write the {what} {path}: folder {folder} does not exist")
    if os.path.isdir(path):
        raise WtaFileError(f"cannot write the {what} {path}: it is a folder")


def load_set(path: str) -> dict[str, np.ndarray]:
    """Load a scenario set and check it whole (:func:`check_set`): a file that is not a ``.npz`` archive, a
    truncated or damaged member, a missing or unknown key, a wrong shape or dtype, a non-finite or negative
    value, a valid path without geometry, unreadable constants: each a :class:`WtaFileError` naming the file
    and the problem. Never unpickles."""
    import zipfile
    import zlib

    if not os.path.exists(path):
        raise WtaFileError(f"scenario set {path} does not exist")
    if os.path.isdir(path):
        raise WtaFileError(f"scenario set {path} is a folder, not a .npz file")
    with open(path, "rb") as fh:
        head = fh.read(4)
    if head != ZIP_MAGIC:
        raise WtaFileError(f"{path}: not a scenario set (a .npz archive, as wta prep writes); its first bytes are "
                           f"{head!r}")
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error) as exc:
        reason = str(exc)
        if "allow_pickle" in reason or "pickled" in reason:
            reason = "a member holds Python objects (pickled data), which a scenario set never does"
        raise WtaFileError(f"{path}: damaged or truncated scenario set ({type(exc).__name__}: {reason})") from exc
    check_set(data, path)
    return data


def check_set(data: Mapping[str, np.ndarray], where: str = "scenario set") -> None:
    """Every key of docs/model.md section 7 and no unknown one, each of its dtype kind and shape, every value
    finite and in range, every valid path with a geometry, the constants readable. Raises
    :class:`WtaFileError` naming ``where`` and the first problem."""
    missing = [k for k in SET_KEYS if k not in data]
    if missing:
        raise WtaFileError(f"{where}: lacks the keys {missing}")
    unknown = sorted(set(data) - set(SET_KEYS) - set(EXTRA_KEYS))
    if unknown:
        raise WtaFileError(f"{where}: unknown keys {unknown} (a scenario set holds {', '.join(SET_KEYS)} and "
                           f"optionally {', '.join(EXTRA_KEYS)})")
    for key, kind in {**KEY_KINDS, **{k: v for k, v in EXTRA_KEYS.items() if k in data}}.items():
        got = np.asarray(data[key]).dtype.kind
        ok = got == kind or (kind == "f" and got in "iu") or (kind == "i" and got == "u") or (kind == "u" and got in "iu")
        if not ok:
            raise WtaFileError(f"{where}: {key} has dtype {np.asarray(data[key]).dtype}, expected "
                               f"{ {'f': 'float', 'i': 'integer', 'u': 'integer', 'b': 'bool', 'U': 'text'}[kind]}")
    check_set_shapes(data, where)
    for key in ("unit_pos", "target_pos", "target_fp", *METRIC_KEYS):
        values = np.asarray(data[key], float)
        if not np.isfinite(values).all():
            idx = tuple(int(i) for i in np.argwhere(~np.isfinite(values))[0])
            raise WtaFileError(f"{where}: {key} holds a non-finite value ({values[idx]}) at index {list(idx)}")
        if key in METRIC_KEYS and (values < 0).any():
            idx = tuple(int(i) for i in np.argwhere(values < 0)[0])
            raise WtaFileError(f"{where}: {key} must not be negative; {values[idx]} at index {list(idx)}")
    day = np.asarray(data["day"])
    if day.size and not np.isin(day, (0, 1)).all():
        raise WtaFileError(f"{where}: day must be 0 (night) or 1 (day), got {sorted(set(day.ravel().tolist()))[:5]}")
    valid = np.asarray(data["path_valid"], bool)
    xy = np.asarray(data["path_xy"], float)
    drawn = np.isfinite(xy[..., :2, :]).all(axis=(-1, -2)) if xy.shape[4] >= 2 else np.zeros(valid.shape, bool)
    if (valid & ~drawn).any():
        s, i, j, l = (int(x) for x in np.argwhere(valid & ~drawn)[0])
        raise WtaFileError(f"{where}: scenario {s}, unit {i}, target {j}: path {l} is marked valid but has no "
                           f"geometry in path_xy (fewer than two finite points)")
    if (valid & (np.asarray(data["dis"]) <= 0)).any():
        s, i, j, l = (int(x) for x in np.argwhere(valid & (np.asarray(data["dis"]) <= 0))[0])
        raise WtaFileError(f"{where}: scenario {s}, unit {i}, target {j}: valid path {l} has length dis <= 0")
    try:
        set_params(data)
    except (ValueError, TypeError, KeyError, AttributeError) as exc:
        raise WtaFileError(f"{where}: params_json (the model constants) is unreadable: {exc}") from exc


def set_sizes(data: Mapping[str, np.ndarray]) -> tuple[int, int, int, int]:
    s, n, k, l = data["path_valid"].shape
    return s, n, k, l


def check_set_shapes(data: Mapping[str, np.ndarray], where: str = "scenario set") -> None:
    pv = np.asarray(data["path_valid"])
    if pv.ndim != 4:
        raise WtaFileError(f"{where}: path_valid must be [S, N, K, L], got shape {pv.shape}")
    s, n, k, l = pv.shape
    if min(s, n, k, l) < 1:
        raise WtaFileError(f"{where}: empty set (S={s}, N={n}, K={k}, L={l}; every size must be at least 1)")
    expect = {"unit_type": (s, n), "unit_pos": (s, n, 2), "target_pos": (s, k, 2), "target_fp": (s, k),
              "day": (s,), **{m: (s, n, k, l) for m in METRIC_KEYS}}
    for key, shape in {**expect, "unit_mask": (s, n), "target_mask": (s, k), "unit_ids": (s, n),
                       "target_ids": (s, k), "staging_center": (s, 2)}.items():
        if key not in data:
            continue
        got = np.asarray(data[key]).shape
        if got != shape:
            raise WtaFileError(f"{where}: {key} has shape {got}, expected {shape} (S={s}, N={n}, K={k}, L={l})")
    for key in ("params_json", "meta_json", "map_name", "map_source", "map_res"):
        if key in data and np.asarray(data[key]).shape != ():
            raise WtaFileError(f"{where}: {key} must be a single value, got shape {np.asarray(data[key]).shape}")
    xy = np.asarray(data["path_xy"])
    if xy.ndim != 6 or xy.shape[:4] != (s, n, k, l) or xy.shape[5] != 2:
        raise WtaFileError(f"{where}: path_xy has shape {xy.shape}, expected [{s}, {n}, {k}, {l}, P, 2]")
    ut = np.asarray(data["unit_type"])
    if ut.size and (ut.min() < 0 or ut.max() > 3):
        raise WtaFileError(f"{where}: unit_type must hold 0..3 (zh, hq, zj, bz)")
    if np.any(np.asarray(data["target_fp"]) <= 0):
        raise WtaFileError(f"{where}: target_fp must be positive")


def set_params(data: Mapping[str, np.ndarray]) -> Params:
    """The model constants a set was made with (its ``params_json``)."""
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
        if not isinstance(p.get("target"), list) or not isinstance(p.get("path"), list):
            raise WtaFileError(f"scenario {si}: the plan's 'target' and 'path' must be lists of integers")
        t, q = list(p["target"]), list(p["path"])
        if len(t) != n or len(q) != n:
            raise WtaFileError(f"scenario {si}: plan has {len(t)} targets and {len(q)} paths for {n} units")
        for i in range(n):
            ti, qi = t[i], q[i]
            if isinstance(ti, bool) or isinstance(qi, bool) or not isinstance(ti, (int, np.integer)) \
                    or not isinstance(qi, (int, np.integer)):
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
