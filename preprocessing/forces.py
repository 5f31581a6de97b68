"""A user's forces on a map (``FORCES.json``): reading, checking, and building their one-scenario set.

The file (see ``examples/forces_helsinki.json`` and the README) lists our units and the enemy targets::

    {
      "coordinates": "lonlat",          # or "metres": the map's projected metres (default)
      "day": 1,                         # 1 day, 0 night (default 1)
      "paths_per_pair": 20,             # candidate paths per unit-target pair, L (default 20)
      "params": {"beta": [0.25, 0.25, 0.25, 0.25]},   # optional: model constants of docs/model.md section 1
      "units":   [{"id": "cmd", "type": "zh", "position": [24.9445, 60.1702]}, ...],
      "targets": [{"id": "T1", "position": [24.9470, 60.1745], "firepower": 4.5}, ...]
    }

Unit types are ``zh`` (command), ``hq`` (logistics), ``zj`` (armored), ``bz`` (support), their long names, or
``0..3``. The model's constants are per type, not per unit, so a unit entry takes no other keys; a change of a
constant goes into ``params`` and holds for every unit. Every error names the entry at fault
(``units[2] 'alpha': ...``); an unknown key is an error too (a typo would otherwise be ignored silently).

Example:
    >>> ctx = load_map(None, params)                                    # doctest: +SKIP
    >>> forces = read_forces("examples/forces_helsinki.json", ctx, params)  # doctest: +SKIP
    >>> arrays = forces_set(ctx, forces, params)                        # doctest: +SKIP
"""
from __future__ import annotations

import dataclasses
import math
import os
from typing import Any, Mapping

import numpy as np

from .errors import PrepError
from .fileio import read_json
from .projection import projection_of

TYPE_CODES = {"zh": 0, "command": 0, "hq": 1, "logistics": 1, "zj": 2, "armored": 2, "armoured": 2, "bz": 3,
              "support": 3}
TOP_KEYS = {"coordinates", "day", "paths_per_pair", "params", "units", "targets", "name", "comment"}
UNIT_KEYS = {"id", "type", "position", "comment"}
TARGET_KEYS = {"id", "position", "firepower", "comment"}
COORDINATES = ("metres", "lonlat")
DEFAULT_PATHS = 20


class ForcesError(PrepError):
    """A forces file that is malformed or does not fit its map; the message names the file and the entry."""


@dataclasses.dataclass(frozen=True)
class Forces:
    """Checked forces, positions in the map's projected metres (converted from longitude / latitude)."""

    unit_ids: tuple[str, ...]
    unit_type: np.ndarray  # [N] int, 0 zh, 1 hq, 2 zj, 3 bz
    unit_pos: np.ndarray  # [N, 2] metres
    target_ids: tuple[str, ...]
    target_pos: np.ndarray  # [K, 2] metres
    target_fp: np.ndarray  # [K] Zs
    day: int
    paths: int  # L
    params: dict[str, Any]  # overrides of the model constants (names of docs/model.md section 1)
    coordinates: str  # how the file gave the positions


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ForcesError(f"{where} must be a finite number, got {value!r}")
    return float(value)


def _position(value: Any, where: str) -> tuple[float, float]:
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise ForcesError(f"{where}.position must be a pair [x, y] (or [longitude, latitude]), got {value!r}")
    return _number(value[0], f"{where}.position[0]"), _number(value[1], f"{where}.position[1]")


def _unknown(entry: Mapping[str, Any], allowed: set[str], where: str) -> None:
    extra = sorted(set(entry) - allowed)
    if extra:
        raise ForcesError(f"{where}: unknown key(s) {extra}; allowed: {sorted(allowed)}")


def _entries(doc: Mapping[str, Any], key: str, src: str) -> list[Mapping[str, Any]]:
    items = doc.get(key)
    if not isinstance(items, list) or not items:
        raise ForcesError(f"{src}: '{key}' must be a non-empty list")
    for i, e in enumerate(items):
        if not isinstance(e, dict):
            raise ForcesError(f"{src}: {key}[{i}] must be an object, got {type(e).__name__}")
    return items


def _ids(items: list[Mapping[str, Any]], key: str, prefix: str, src: str) -> list[str]:
    ids = [str(e.get("id", f"{prefix}{i}")) for i, e in enumerate(items)]
    seen: dict[str, int] = {}
    for i, name in enumerate(ids):
        if name in seen:
            raise ForcesError(f"{src}: {key}[{i}] and {key}[{seen[name]}] share the id {name!r}")
        seen[name] = i
    return ids


def parse_forces(doc: Any, known_params: Mapping[str, Any], src: str = "FORCES.json") -> dict[str, Any]:
    """Check the form of a forces document (no map needed); positions as given. Raises :class:`ForcesError`."""
    if not isinstance(doc, dict):
        raise ForcesError(f"{src}: the top level must be an object with 'units' and 'targets'")
    _unknown(doc, TOP_KEYS, src)
    coords = doc.get("coordinates", "metres")
    if coords not in COORDINATES:
        raise ForcesError(f"{src}: 'coordinates' must be one of {list(COORDINATES)}, got {coords!r}")
    day = doc.get("day", 1)
    if day in ("day", "night"):
        day = 1 if day == "day" else 0
    if isinstance(day, bool):
        day = int(day)
    if day not in (0, 1):
        raise ForcesError(f"{src}: 'day' must be 1 (day) or 0 (night), got {day!r}")
    paths = doc.get("paths_per_pair", DEFAULT_PATHS)
    if isinstance(paths, bool) or not isinstance(paths, int) or not 1 <= paths <= 64:
        raise ForcesError(f"{src}: 'paths_per_pair' must be an integer 1..64, got {paths!r}")
    params = doc.get("params", {})
    if not isinstance(params, dict):
        raise ForcesError(f"{src}: 'params' must be an object of model constants, got {type(params).__name__}")
    bad = sorted(set(params) - set(known_params) - {"projection"})
    if bad or "projection" in params:
        raise ForcesError(f"{src}: params: unknown constant(s) {bad or ['projection']}; known: "
                          f"{', '.join(sorted(k for k in known_params if k != 'projection'))}")
    units = _entries(doc, "units", src)
    unit_ids = _ids(units, "units", "u", src)
    unit_type, unit_pos = [], []
    for i, (e, name) in enumerate(zip(units, unit_ids)):
        where = f"{src}: units[{i}] {name!r}"
        _unknown(e, UNIT_KEYS, where)
        t = e.get("type")
        if isinstance(t, str) and t.lower() in TYPE_CODES:
            code = TYPE_CODES[t.lower()]
        elif isinstance(t, int) and not isinstance(t, bool) and 0 <= t <= 3:
            code = t
        else:
            raise ForcesError(f"{where}: type {t!r} is not a unit type: use zh (command), hq (logistics), "
                              f"zj (armored), bz (support), or 0..3")
        unit_type.append(code)
        unit_pos.append(_position(e.get("position"), where))
    targets = _entries(doc, "targets", src)
    target_ids = _ids(targets, "targets", "T", src)
    target_pos, target_fp = [], []
    for j, (e, name) in enumerate(zip(targets, target_ids)):
        where = f"{src}: targets[{j}] {name!r}"
        _unknown(e, TARGET_KEYS, where)
        if "firepower" not in e:
            raise ForcesError(f"{where}: 'firepower' (the target's Zs) is missing")
        fp = _number(e["firepower"], f"{where}.firepower")
        if fp <= 0:
            raise ForcesError(f"{where}: firepower must be positive, got {fp}")
        target_fp.append(fp)
        target_pos.append(_position(e.get("position"), where))
    return {"coordinates": coords, "day": int(day), "paths": int(paths), "params": dict(params),
            "unit_ids": tuple(unit_ids), "unit_type": np.asarray(unit_type, np.int64),
            "unit_pos": np.asarray(unit_pos, np.float64).reshape(-1, 2), "target_ids": tuple(target_ids),
            "target_pos": np.asarray(target_pos, np.float64).reshape(-1, 2),
            "target_fp": np.asarray(target_fp, np.float64)}


def map_bounds(ctx) -> tuple[float, float, float, float]:
    """``(x0, y0, x1, y1)``: the map raster's extent in metres."""
    g = ctx.raster.grid
    return (g.origin_x - g.res / 2, g.origin_y - (g.height - 0.5) * g.res, g.origin_x + (g.width - 0.5) * g.res,
            g.origin_y + g.res / 2)


def _check_on_map(ctx, pos_m: np.ndarray, given: np.ndarray, names: list[str], coords: str) -> None:
    """A clear error for a position off the map, with a hint when the numbers look like the other CRS."""
    x0, y0, x1, y1 = map_bounds(ctx)
    for (x, y), (gx, gy), name in zip(pos_m, given, names):
        if x0 <= x <= x1 and y0 <= y <= y1:
            continue
        msg = (f"{name} at {'lon/lat ' if coords == 'lonlat' else ''}({gx:.6g}, {gy:.6g}) lies outside the map "
               f"{ctx.raster.name!r} (x {x0:.0f}..{x1:.0f} m, y {y0:.0f}..{y1:.0f} m")
        if coords == "lonlat":
            msg += f"; it projects to ({x:.0f}, {y:.0f}) m)"
        else:
            msg += ")"
            if abs(gx) <= 180 and abs(gy) <= 90:
                msg += "; the numbers look like longitude/latitude: set \"coordinates\": \"lonlat\""
        raise ForcesError(msg)


def load_forces(path: str, known_params: Mapping[str, Any]) -> dict[str, Any]:
    """Read ``FORCES.json`` and check its form (no map needed): :func:`parse_forces` of the file."""
    doc = read_json(path, "forces file", ForcesError)
    return parse_forces(doc, known_params, os.path.basename(path))


def place_forces(d: Mapping[str, Any], ctx, src: str = "FORCES.json") -> Forces:
    """Parsed forces (:func:`parse_forces`) on the map of ``ctx``: positions converted to the map's metres and
    checked to lie on it (inside buildings is checked when the scenario is built).

    Raises:
        ForcesError: a position outside the map (with a hint where it looks like the other kind of
            coordinates), longitude / latitude on a map whose CRS is not known.
    """
    unit_names = [f"{src}: units[{i}] {n!r}" for i, n in enumerate(d["unit_ids"])]
    target_names = [f"{src}: targets[{j}] {n!r}" for j, n in enumerate(d["target_ids"])]
    given_u, given_t = d["unit_pos"], d["target_pos"]
    if d["coordinates"] == "lonlat":
        tm = projection_of(ctx.crs)
        if tm is None:
            raise ForcesError(f"{src}: positions are longitude/latitude, but the map {ctx.raster.name!r} has no "
                              f"known Transverse Mercator / UTM CRS ({ctx.crs.get('kind', 'unknown')}); give "
                              f"positions in the map's metres (\"coordinates\": \"metres\")")
        for names, arr in ((unit_names, given_u), (target_names, given_t)):
            for name, (lon, lat) in zip(names, arr):
                if not (-180 <= lon <= 180 and -90 <= lat <= 90):
                    raise ForcesError(f"{name}: ({lon:.6g}, {lat:.6g}) is not longitude/latitude; for the map's "
                                      f"metres set \"coordinates\": \"metres\"")
        unit_pos = np.stack(tm.forward(given_u[:, 0], given_u[:, 1]), -1)
        target_pos = np.stack(tm.forward(given_t[:, 0], given_t[:, 1]), -1)
    else:
        unit_pos, target_pos = given_u, given_t
    _check_on_map(ctx, unit_pos, given_u, unit_names, d["coordinates"])
    _check_on_map(ctx, target_pos, given_t, target_names, d["coordinates"])
    return Forces(unit_ids=d["unit_ids"], unit_type=d["unit_type"], unit_pos=unit_pos, target_ids=d["target_ids"],
                  target_pos=target_pos, target_fp=d["target_fp"], day=d["day"], paths=d["paths"],
                  params=d["params"], coordinates=d["coordinates"])


def read_forces(path: str, ctx, params: Mapping[str, Any]) -> Forces:
    """:func:`load_forces` then :func:`place_forces` on the map of ``ctx``."""
    return place_forces(load_forces(path, params), ctx, os.path.basename(path))


def forces_set(ctx, forces: Forces, params: Mapping[str, Any], source: str = "") -> dict[str, np.ndarray]:
    """The one-scenario set (docs/model.md section 7) of ``forces``, with the ids as ``unit_ids`` / ``target_ids``.

    A unit that cannot reach a target has no path to it (it can only go elsewhere or stay in reserve); a target
    that no unit reaches is an error, as is a unit or target inside a building or too close to one.
    """
    from .scenarios import build_scenario, provenance, stack_scenarios

    src = os.path.basename(source) or "FORCES.json"
    scen = build_scenario(ctx, forces.unit_type, forces.unit_pos, forces.target_pos, forces.target_fp, forces.day,
                          forces.paths, params,
                          unit_names=[f"{src}: units[{i}] {n!r}" for i, n in enumerate(forces.unit_ids)],
                          target_names=[f"{src}: targets[{j}] {n!r}" for j, n in enumerate(forces.target_ids)],
                          allow_unreachable=True)
    arrays = stack_scenarios([scen], forces.paths)
    arrays.update(provenance(ctx, params, family="forces", seed=None, forces=src))
    arrays["unit_ids"] = np.asarray(forces.unit_ids, dtype=str)[None]
    arrays["target_ids"] = np.asarray(forces.target_ids, dtype=str)[None]
    return arrays
