"""Plans as GeoJSON (RFC 7946) for GIS tools: chosen paths as LineStrings, units and targets as Points.

Coordinates are WGS 84 longitude / latitude, converted from the set's projected metres by the projection its
map recorded (``params_json["projection"]``, :func:`preprocessing.projection.projection_of`). Where that is not
known (a raster map, a shapefile without ``.prj``), the coordinates stay in the map's metres: the file then says
so in its ``wta_coordinates`` member and is not RFC 7946 (which allows WGS 84 only); :func:`plan_geojson` returns
that fact so callers can warn.

Every feature carries ``kind`` (``"path"``, ``"unit"``, ``"target"``, ``"candidate"``) and the plan's indices
and names; a path carries the metrics of docs/model.md sections 2 and 3 of its unit on it.

Example:
    >>> doc, lonlat = plan_geojson(data, 0, record)     # doctest: +SKIP
    >>> write_geojson("plan.geojson", doc)               # doctest: +SKIP
"""
from __future__ import annotations

import json
from typing import Any, Callable, Mapping

import numpy as np

from wta_jax.preprocessing.projection import projection_of
from wta_jax.describe import short_floats, scenario_arrays
from wta_jax.io import atomic_write_text, entity_ids
from wta_jax.params import TYPE_NAMES

DIGITS_LONLAT = 8  # 1e-8 degrees: about a millimetre
DIGITS_METRES = 3


def _transform(data: Mapping[str, np.ndarray]) -> tuple[Callable[[np.ndarray], np.ndarray], bool]:
    """``(metres [P, 2] -> coordinates [P, 2], lonlat?)`` for the set's map."""
    params = json.loads(str(np.asarray(data["params_json"])))
    tm = projection_of(params.get("projection"))
    if tm is None:
        return (lambda xy: np.round(np.asarray(xy, np.float64), DIGITS_METRES)), False

    def to_lonlat(xy: np.ndarray) -> np.ndarray:
        xy = np.asarray(xy, np.float64)
        lon, lat = tm.inverse(xy[..., 0], xy[..., 1])
        return np.round(np.stack([lon, lat], -1), DIGITS_LONLAT)

    return to_lonlat, True


def _line(coords: np.ndarray) -> dict[str, Any]:
    return {"type": "LineString", "coordinates": coords.tolist()}


def _point(coord: np.ndarray) -> dict[str, Any]:
    return {"type": "Point", "coordinates": np.asarray(coord).tolist()}


def _feature(geometry: dict, properties: dict) -> dict[str, Any]:
    return {"type": "Feature", "geometry": geometry, "properties": properties}


def _vertices(data: Mapping[str, np.ndarray], index: int, i: int, j: int, k: int) -> np.ndarray:
    xy = np.asarray(data["path_xy"][index, i, j, k], np.float64)
    return xy[~np.isnan(xy[:, 0])]


def _collection(features: list, lonlat: bool, data: Mapping[str, np.ndarray], **members: Any) -> dict[str, Any]:
    doc: dict[str, Any] = {"type": "FeatureCollection", "features": features,
                           "wta_coordinates": "WGS 84 longitude/latitude" if lonlat else
                           "the map's projected metres (its CRS is not known: not RFC 7946)"}
    if "map_name" in data:
        doc["wta_map"] = str(np.asarray(data["map_name"]))
    doc.update(members)
    return doc


def plan_geojson(data: Mapping[str, np.ndarray], index: int, record: Mapping[str, Any]
                 ) -> tuple[dict[str, Any], bool]:
    """The plan of a :func:`wta_jax.describe.plan_record` as a FeatureCollection; and whether its coordinates
    are longitude / latitude.

    Features: one LineString per assigned unit (from the unit to its target, along its chosen path), one Point
    per unit (``role``: ``"assigned"`` or ``"reserve"``) and one per target (its group and coverage).
    """
    to_xy, lonlat = _transform(data)
    units, targets = entity_ids(data, index)
    groups = {g["target"]: g for g in record["groups"]}
    feats = []
    for u in record["units"]:
        if u["target"] < 0:
            continue
        props = {"kind": "path", "unit": u["index"], "unit_id": u["id"], "unit_type": u["type"],
                 "target": u["target"], "target_id": u["target_id"], "group": u["target_id"], "path": u["path"],
                 **{key: u[key] for key in ("dis_m", "c_min", "cong", "exposed_m", "danger", "m", "de", "web",
                                            "Pdes", "Ele", "allowed")}}
        feats.append(_feature(_line(to_xy(_vertices(data, index, u["index"], u["target"], u["path"]))), props))
    upos = np.asarray(data["unit_pos"][index], np.float64)
    for u in record["units"]:
        feats.append(_feature(_point(to_xy(upos[u["index"]])), {
            "kind": "unit", "unit": u["index"], "unit_id": u["id"], "unit_type": u["type"],
            "firepower": u["firepower"], "role": "reserve" if u["target"] < 0 else "assigned",
            "target": u["target"], "target_id": u["target_id"], "group": u["target_id"], "path": u["path"]}))
    tpos = np.asarray(data["target_pos"][index], np.float64)
    for j, name in enumerate(targets):
        g = groups[j]
        feats.append(_feature(_point(to_xy(tpos[j])), {
            "kind": "target", "target": j, "target_id": name, "firepower": g["Zs"], "group": name,
            "units": g["units"], "effective_firepower": g["effective_firepower"],
            "firepower_ratio": g["firepower_ratio"], "covered": g["covered"], "time_min": g["time_min"],
            "threat": g["threat"]}))
    f = record["figures"]
    return _collection(feats, lonlat, data, wta_plan={"J": f["J"], "feasible": f["feasible"], "V": f["V"],
                                                      "scenario_index": int(index)}), lonlat


def candidates_geojson(data: Mapping[str, np.ndarray], index: int, record: Mapping[str, Any] | None = None
                       ) -> tuple[dict[str, Any], bool]:
    """Every candidate path of scenario ``index`` as a LineString (``chosen``: whether the plan takes it), with
    its base and derived metrics; and whether the coordinates are longitude / latitude."""
    to_xy, lonlat = _transform(data)
    units, targets = entity_ids(data, index)
    scen, der = scenario_arrays(data, index)
    valid = np.asarray(data["path_valid"][index])
    utype = np.asarray(data["unit_type"][index])
    chosen = set()
    if record is not None:
        chosen = {(u["index"], u["target"], u["path"]) for u in record["units"] if u["target"] >= 0}
    feats = []
    for i, j, k in zip(*np.nonzero(valid)):
        props = {"kind": "candidate", "unit": int(i), "unit_id": units[i], "unit_type": TYPE_NAMES[utype[i]],
                 "target": int(j), "target_id": targets[j], "path": int(k), "chosen": (i, j, k) in chosen,
                 "allowed": bool(der.allowed[i, j, k]), "dis_m": float(scen.dis[i, j, k]),
                 "c_min": float(der.c[i, j, k]), "cong": float(scen.cong[i, j, k]),
                 "exposed_m": float(scen.exposed[i, j, k]), "danger": float(scen.danger[i, j, k]),
                 "m": float(der.m[i, j, k]), "de": float(der.de[i, j, k]), "web": float(der.web[i, j, k])}
        feats.append(_feature(_line(to_xy(_vertices(data, index, i, j, k))), short_floats(props)))
    return _collection(feats, lonlat, data), lonlat


def write_geojson(path: str, doc: Mapping[str, Any]) -> None:
    """Write a GeoJSON document (temporary file, then renamed)."""
    atomic_write_text(path, json.dumps(doc, separators=(",", ":")) + "\n")
