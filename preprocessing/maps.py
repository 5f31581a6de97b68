"""Reading maps: building footprints (ESRI Shapefile, GeoJSON) or a grayscale raster (PNG, scan, photo).

Footprints come back as a :class:`Footprints`: a list of polygons, each a list of rings (``[P, 2]`` float64
arrays, metres, in the map's projected coordinate system), the first ring the outer boundary, the rest holes.
A map given in longitude/latitude is projected to UTM (zone of its centre) before anything else; the projection
is recorded in ``Footprints.crs``.

Example:
    >>> fp = read_footprints("wta_jax/data/maps/helsinki_kluuvi/helsinki_kluuvi.shp")  # doctest: +SKIP
    >>> len(fp.polygons), fp.crs["kind"]  # doctest: +SKIP
    (446, 'projected')
"""
from __future__ import annotations

import dataclasses
import json
import os
from typing import Any

import numpy as np

from .errors import MapError
from .projection import _wkt_linear_unit, lonlat_to_utm


@dataclasses.dataclass(frozen=True)
class Footprints:
    polygons: list[list[np.ndarray]]  # polygon -> rings -> [P, 2] metres; ring 0 outer, others holes
    crs: dict[str, Any]  # {"kind": "projected"|"utm-from-lonlat"|"unknown", "wkt"?: str, "utm_zone"?: int, ...}
    name: str

    @property
    def bbox(self) -> tuple[float, float, float, float]:
        pts = np.concatenate([r for poly in self.polygons for r in poly])
        return float(pts[:, 0].min()), float(pts[:, 1].min()), float(pts[:, 0].max()), float(pts[:, 1].max())

    @property
    def extent_m(self) -> float:
        """The longer side of the footprints' bounding box (docs/model.md section 6)."""
        x0, y0, x1, y1 = self.bbox
        return max(x1 - x0, y1 - y0)


# --------------------------------------------------------------------------------------------- projection
def _looks_lonlat(rings: list[np.ndarray]) -> bool:
    pts = np.concatenate(rings)
    return bool(np.all(np.abs(pts[:, 0]) <= 180) and np.all(np.abs(pts[:, 1]) <= 90))


def _project_polygons(polygons: list[list[np.ndarray]]) -> tuple[list[list[np.ndarray]], dict[str, Any]]:
    pts = np.concatenate([r for p in polygons for r in p])
    lon_c, lat_c = float(pts[:, 0].mean()), float(pts[:, 1].mean())
    zone = int((lon_c + 180) // 6) + 1
    north = lat_c >= 0
    out = [[np.stack(lonlat_to_utm(r[:, 0], r[:, 1], zone, north), axis=1) for r in p] for p in polygons]
    crs = {"kind": "utm-from-lonlat", "utm_zone": zone, "hemisphere": "N" if north else "S",
           "epsg": (32600 if north else 32700) + zone, "datum": "WGS84"}
    return out, crs


def _finish(polygons: list[list[np.ndarray]], crs: dict[str, Any], name: str, lonlat: bool,
            path: str = "") -> Footprints:
    polygons = [p for p in polygons if p and len(p[0]) >= 3]
    if not polygons:
        raise MapError(f"{path or 'map ' + repr(name)}: holds no building polygon (empty map)")
    if lonlat:
        polygons, proj = _project_polygons(polygons)
        crs = {**crs, **proj}
    return Footprints(polygons=polygons, crs=crs, name=name)


# --------------------------------------------------------------------------------------------- shapefiles
def _split_rings(points: np.ndarray, parts: list[int]) -> list[np.ndarray]:
    bounds = list(parts) + [len(points)]
    return [points[a:b] for a, b in zip(bounds[:-1], bounds[1:]) if b - a >= 3]


def _signed_area(ring: np.ndarray) -> float:
    x, y = ring[:, 0], ring[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def _group_shapefile_rings(rings: list[np.ndarray]) -> list[list[np.ndarray]]:
    """ESRI rule: outer rings run clockwise (negative signed area), holes counter-clockwise.

    A hole belongs to the preceding outer ring, which is how every writer orders them. A record of several
    outer rings is a multipolygon and gives several polygons.
    """
    polygons: list[list[np.ndarray]] = []
    for ring in rings:
        if _signed_area(ring) <= 0 or not polygons:
            polygons.append([ring])
        else:
            polygons[-1].append(ring)
    return polygons


def read_shapefile(path: str) -> Footprints:
    import shapefile  # pyshp

    base, ext = os.path.splitext(path)
    if ext.lower() != ".shp":
        base = path
    name = os.path.basename(base)
    for suffix in (".shp", ".shx", ".dbf"):
        if not (os.path.exists(base + suffix) or os.path.exists(base + suffix.upper())):
            raise MapError(f"shapefile {base}.shp is missing its {suffix} file (a shapefile needs .shp, .shx "
                           f"and .dbf side by side)")
    try:
        reader = shapefile.Reader(base)
        shapes = reader.shapes()
    except Exception as exc:  # pyshp raises several kinds for corrupt files
        raise MapError(f"cannot read shapefile {base}.shp: {exc}") from exc
    polygon_types = {shapefile.POLYGON, shapefile.POLYGONZ, shapefile.POLYGONM}
    if reader.shapeType not in polygon_types:
        raise MapError(f"shapefile {base}.shp holds {reader.shapeTypeName} shapes; building footprints must be "
                       f"polygons")
    polygons: list[list[np.ndarray]] = []
    for shape in shapes:
        if shape.shapeType == shapefile.NULL or not shape.points:
            continue
        pts = np.asarray(shape.points, dtype=np.float64)[:, :2]
        polygons.extend(_group_shapefile_rings(_split_rings(pts, list(shape.parts))))
    crs: dict[str, Any] = {"kind": "unknown"}
    prj = base + ".prj"
    lonlat = False
    if os.path.exists(prj):
        wkt = open(prj, encoding="utf-8", errors="replace").read().strip()
        crs = {"kind": "projected" if wkt.upper().startswith("PROJCS") else "geographic", "wkt": wkt}
        lonlat = crs["kind"] == "geographic"
        if crs["kind"] == "projected":
            unit = _wkt_linear_unit(wkt)
            if unit != 1.0:
                polygons = [[r * unit for r in p] for p in polygons]
                crs["scaled_to_metres_by"] = unit
    elif polygons and _looks_lonlat([r for p in polygons for r in p]):
        lonlat = True
    return _finish(polygons, crs, name, lonlat, path)


# --------------------------------------------------------------------------------------------- GeoJSON
def read_geojson(path: str) -> Footprints:
    name = os.path.splitext(os.path.basename(path))[0]
    try:
        with open(path, encoding="utf-8") as fh:
            doc = json.load(fh)
    except (OSError, ValueError) as exc:
        raise MapError(f"cannot read GeoJSON {path}: {exc}") from exc
    if not isinstance(doc, dict):
        raise MapError(f"GeoJSON {path}: the document must be an object (a FeatureCollection, a Feature or a "
                       f"geometry), not a {type(doc).__name__}")
    geoms: list = []
    if doc.get("type") == "FeatureCollection":
        features = doc.get("features", [])
        if not isinstance(features, list):
            raise MapError(f"GeoJSON {path}: 'features' must be a list")
        geoms = [f.get("geometry") or {} if isinstance(f, dict) else None for f in features]
    elif doc.get("type") == "Feature":
        geoms = [doc.get("geometry") or {}]
    else:
        geoms = [doc]
    polygons: list[list[np.ndarray]] = []
    kinds = set()
    for index, g in enumerate(geoms):
        if not isinstance(g, dict):
            raise MapError(f"GeoJSON {path}: feature {index} is not an object with a geometry")
        kind = g.get("type")
        kinds.add(kind if isinstance(kind, str) else None)
        if kind not in ("Polygon", "MultiPolygon"):
            continue
        try:
            polys = [g["coordinates"]] if kind == "Polygon" else list(g["coordinates"])
            for rings in polys:
                arrs = [np.asarray(r, dtype=np.float64)[:, :2] for r in rings if len(r) >= 3]
                for a in arrs:
                    if a.ndim != 2 or a.shape[1] != 2 or not np.isfinite(a).all():
                        raise ValueError("a ring must be a list of finite [x, y] positions")
                if arrs:
                    polygons.append(arrs)
        except (KeyError, TypeError, ValueError, IndexError) as exc:
            raise MapError(f"GeoJSON {path}: feature {index} ({kind}) has malformed coordinates: {exc}") from exc
    if not polygons and kinds & {"Polygon", "MultiPolygon"}:
        raise MapError(f"GeoJSON {path}: no polygon has a ring of at least 3 positions")
    if not polygons and kinds - {None}:
        raise MapError(f"GeoJSON {path} holds {sorted(k for k in kinds if k)} geometries; building footprints "
                       f"must be Polygon or MultiPolygon")
    crs = doc.get("crs") if isinstance(doc.get("crs"), dict) else {}
    props = crs.get("properties") if isinstance(crs.get("properties"), dict) else {}
    crs_name = str(props.get("name", ""))
    projected = bool(crs_name) and not any(s in crs_name.upper() for s in ("CRS84", "4326"))
    lonlat = (not projected) and bool(polygons) and _looks_lonlat([r for p in polygons for r in p])
    crs = {"kind": "projected" if projected or not lonlat else "geographic", "name": crs_name}
    return _finish(polygons, crs, name, lonlat, path)


def read_footprints(path: str) -> Footprints:
    """Read a footprint map by its file ending (.shp, .geojson/.json)."""
    ext = os.path.splitext(path)[1].lower()
    if ext in (".geojson", ".json"):
        return read_geojson(path)
    if ext in (".shp", "") or os.path.exists(path + ".shp"):
        return read_shapefile(path)
    raise MapError(f"unknown map format {ext!r} for {path}: use .shp, .geojson or a raster image (.png/.jpg/.tif)")


RASTER_EXTS = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp")


def is_raster_path(path: str) -> bool:
    return os.path.splitext(path)[1].lower() in RASTER_EXTS


def read_raster_image(path: str) -> np.ndarray:
    """A grayscale image ``[H, W] uint8``; a clear error if the file is missing or not an image."""
    import cv2

    if not os.path.exists(path):
        raise MapError(f"raster map {path} does not exist")
    img = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
    if img is None or img.size == 0:
        raise MapError(f"raster map {path} is not an image OpenCV can read")
    return img
