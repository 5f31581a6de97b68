"""Transverse Mercator both ways (Krüger's series), and the projection of a map's recorded CRS.

A map's footprints are in metres of its projected coordinate system; users and GIS tools speak longitude /
latitude (WGS 84, RFC 7946). Every bundled and test map is UTM (a Transverse Mercator), and a GeoJSON map given
in longitude / latitude is projected to UTM on reading, so one projection family covers them; a map whose CRS
is something else (or unknown) gets ``None`` from :func:`projection_of`, and callers say that longitude /
latitude cannot be used with it.

Krüger's series to third order in ``n``: a forward-inverse round trip in a UTM zone comes back within a
millimetre (0.6 mm at 60 degrees north), far below the 1 m raster. No datum shift is applied: the spheroid is taken from the WKT (WGS 84 and GRS 80 differ by 0.1 mm).

Example:
    >>> tm = TransverseMercator.utm(35, north=True)
    >>> e, n = tm.forward(np.array([27.0]), np.array([60.0]))
    >>> round(float(e[0]), 3), round(float(n[0]), 3)
    (500000.0, 6651411.19)
    >>> lon, lat = tm.inverse(e, n)
    >>> round(float(lon[0]), 7), round(float(lat[0]), 7)
    (27.0, 60.0)
"""
from __future__ import annotations

import dataclasses
import math
import re
from typing import Any, Mapping

import numpy as np

WGS84_A, WGS84_INV_F = 6378137.0, 298.257223563


@dataclasses.dataclass(frozen=True)
class TransverseMercator:
    """A Transverse Mercator projection: longitude / latitude (degrees) <-> easting / northing (metres)."""

    lon0: float  # central meridian, degrees
    lat0: float = 0.0  # latitude of origin, degrees
    k0: float = 0.9996  # scale on the central meridian
    false_easting: float = 500000.0  # metres
    false_northing: float = 0.0  # metres
    a: float = WGS84_A  # semi-major axis, metres
    inv_f: float = WGS84_INV_F  # inverse flattening

    @classmethod
    def utm(cls, zone: int, north: bool = True) -> "TransverseMercator":
        if not 1 <= int(zone) <= 60:
            raise ValueError(f"UTM zone must be 1..60, got {zone}")
        return cls(lon0=-183.0 + 6.0 * int(zone), false_northing=0.0 if north else 10000000.0)

    # The series' constants: n, the rectifying radius A, and the forward (alpha) and inverse (beta, delta)
    # coefficients (Krüger 1912, third order).
    @property
    def _n(self) -> float:
        f = 1.0 / self.inv_f
        return f / (2.0 - f)

    @property
    def _big_a(self) -> float:
        n = self._n
        return self.a / (1 + n) * (1 + n**2 / 4 + n**4 / 64)

    def _xi_eta(self, lon: np.ndarray, lat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = self._n
        alpha = (n / 2 - 2 * n**2 / 3 + 5 * n**3 / 16, 13 * n**2 / 48 - 3 * n**3 / 5, 61 * n**3 / 240)
        phi, lam = np.radians(lat), np.radians(lon - self.lon0)
        two_sqrt_n = 2 * math.sqrt(n) / (1 + n)
        t = np.sinh(np.arctanh(np.sin(phi)) - two_sqrt_n * np.arctanh(two_sqrt_n * np.sin(phi)))
        xi = np.arctan2(t, np.cos(lam))
        eta = np.arctanh(np.sin(lam) / np.sqrt(1 + t**2))
        e = eta + sum(al * np.cos(2 * j * xi) * np.sinh(2 * j * eta) for j, al in enumerate(alpha, 1))
        nn = xi + sum(al * np.sin(2 * j * xi) * np.cosh(2 * j * eta) for j, al in enumerate(alpha, 1))
        return e, nn

    def _northing_of_origin(self) -> float:
        if self.lat0 == 0.0:
            return 0.0
        _, nn = self._xi_eta(np.array([self.lon0]), np.array([self.lat0]))
        return float(self.k0 * self._big_a * nn[0])

    def forward(self, lon: np.ndarray, lat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Longitude, latitude (degrees, any shape) -> easting, northing (metres)."""
        lon, lat = np.asarray(lon, np.float64), np.asarray(lat, np.float64)
        e, nn = self._xi_eta(lon, lat)
        ka = self.k0 * self._big_a
        return self.false_easting + ka * e, self.false_northing + ka * nn - self._northing_of_origin()

    def inverse(self, easting: np.ndarray, northing: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Easting, northing (metres, any shape) -> longitude, latitude (degrees)."""
        n = self._n
        beta = (n / 2 - 2 * n**2 / 3 + 37 * n**3 / 96, n**2 / 48 + n**3 / 15, 17 * n**3 / 480)
        delta = (2 * n - 2 * n**2 / 3 - 2 * n**3, 7 * n**2 / 3 - 8 * n**3 / 5, 56 * n**3 / 15)
        ka = self.k0 * self._big_a
        xi = (np.asarray(northing, np.float64) - self.false_northing + self._northing_of_origin()) / ka
        eta = (np.asarray(easting, np.float64) - self.false_easting) / ka
        xi_p = xi - sum(b * np.sin(2 * j * xi) * np.cosh(2 * j * eta) for j, b in enumerate(beta, 1))
        eta_p = eta - sum(b * np.cos(2 * j * xi) * np.sinh(2 * j * eta) for j, b in enumerate(beta, 1))
        chi = np.arcsin(np.sin(xi_p) / np.cosh(eta_p))
        phi = chi + sum(d * np.sin(2 * j * chi) for j, d in enumerate(delta, 1))
        lam = np.arctan2(np.sinh(eta_p), np.cos(xi_p))
        return self.lon0 + np.degrees(lam), np.degrees(phi)

    def to_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)


def lonlat_to_utm(lon: np.ndarray, lat: np.ndarray, zone: int, north: bool) -> tuple[np.ndarray, np.ndarray]:
    """WGS 84 longitude / latitude (degrees) to UTM easting / northing (metres) of ``zone``."""
    return TransverseMercator.utm(zone, north).forward(lon, lat)


# --------------------------------------------------------------------------------------------- from a CRS
def _wkt_number(wkt: str, key: str) -> float | None:
    m = re.search(r'PARAMETER\[\s*"' + key + r'"\s*,\s*([-+0-9.eE]+)\s*\]', wkt, re.IGNORECASE)
    return float(m.group(1)) if m else None


def _wkt_linear_unit(wkt: str) -> float:
    """Metres per unit of a PROJCS (the last UNIT in the WKT is the linear one)."""
    idx = wkt.upper().rfind("UNIT[")
    if idx < 0:
        return 1.0
    try:
        return float(wkt[idx:].split(",")[1].split("]")[0])
    except (IndexError, ValueError):
        return 1.0


def projection_from_wkt(wkt: str) -> TransverseMercator | None:
    """The Transverse Mercator of an ESRI / OGC WKT ``PROJCS``, or ``None`` for any other projection.

    False easting and northing are converted to metres by the WKT's linear unit, as the footprints are.
    """
    if not wkt.upper().startswith("PROJCS"):
        return None
    m = re.search(r'PROJECTION\[\s*"([^"]+)"', wkt, re.IGNORECASE)
    if not m or m.group(1).replace(" ", "_").lower() != "transverse_mercator":
        return None
    lon0 = _wkt_number(wkt, "Central_Meridian")
    if lon0 is None:
        return None
    unit = _wkt_linear_unit(wkt)
    sph = re.search(r'SPHEROID\[\s*"[^"]*"\s*,\s*([-+0-9.eE]+)\s*,\s*([-+0-9.eE]+)', wkt, re.IGNORECASE)
    a, inv_f = (float(sph.group(1)), float(sph.group(2))) if sph else (WGS84_A, WGS84_INV_F)
    get = lambda key, default: v if (v := _wkt_number(wkt, key)) is not None else default  # noqa: E731
    return TransverseMercator(lon0=lon0, lat0=get("Latitude_Of_Origin", 0.0), k0=get("Scale_Factor", 1.0),
                              false_easting=get("False_Easting", 0.0) * unit,
                              false_northing=get("False_Northing", 0.0) * unit, a=a, inv_f=inv_f)


def _utm_from_epsg(code: int) -> TransverseMercator | None:
    if 32601 <= code <= 32660:
        return TransverseMercator.utm(code - 32600, True)
    if 32701 <= code <= 32760:
        return TransverseMercator.utm(code - 32700, False)
    return None


def projection_of(crs: Mapping[str, Any] | None) -> TransverseMercator | None:
    """The projection from longitude / latitude to a map's metres, from the CRS record a map reader made
    (``Footprints.crs``, kept in every set's ``params_json`` as ``projection``); ``None`` where it is not
    known or not a Transverse Mercator."""
    if not crs:
        return None
    kind = crs.get("kind")
    if kind == "utm-from-lonlat" and "utm_zone" in crs:
        return TransverseMercator.utm(int(crs["utm_zone"]), crs.get("hemisphere", "N") == "N")
    if kind == "projected" and crs.get("wkt"):
        return projection_from_wkt(str(crs["wkt"]))
    if kind == "projected" and crs.get("name"):  # a GeoJSON map's named CRS: UTM by EPSG code
        m = re.search(r"(\d{5})\s*$", str(crs["name"]))
        return _utm_from_epsg(int(m.group(1))) if m else None
    return None
