"""Rasterising footprints, thresholding images, and the per-pixel layers every later stage reads.

Pixel convention: pixel ``(col, row)`` has its centre at ``x = origin_x + col * res``,
``y = origin_y - row * res`` (rows grow southwards). Path vertices, units and targets sit on pixel centres, so
metres and pixels convert exactly.
"""
from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from .errors import MapError
from .maps import Footprints

MARGIN_M = 20.0  # free border around the footprints' bounding box, so units can pass the outermost buildings


@dataclasses.dataclass(frozen=True)
class Grid:
    origin_x: float  # x of the centre of pixel column 0, metres
    origin_y: float  # y of the centre of pixel row 0, metres
    res: float  # metres per pixel
    height: int
    width: int

    def to_px(self, xy: np.ndarray) -> np.ndarray:
        """``[..., 2]`` metres -> ``[..., 2]`` float pixel coordinates ``(col, row)``."""
        xy = np.asarray(xy, dtype=np.float64)
        return np.stack([(xy[..., 0] - self.origin_x) / self.res, (self.origin_y - xy[..., 1]) / self.res], -1)

    def to_m(self, cr: np.ndarray) -> np.ndarray:
        """``[..., 2]`` pixel coordinates ``(col, row)`` -> ``[..., 2]`` metres."""
        cr = np.asarray(cr, dtype=np.float64)
        return np.stack([self.origin_x + cr[..., 0] * self.res, self.origin_y - cr[..., 1] * self.res], -1)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class MapRaster:
    """Everything per-pixel that the graph, the paths and the metrics need. Built once per map."""

    grid: Grid
    image: np.ndarray  # [H, W] uint8: buildings 0, free space 255 (the binary map)
    clearance_m: np.ndarray  # [H, W] float32: distance from each pixel to the nearest building pixel, metres
    motion_free: np.ndarray  # [H, W] bool: free for motion (farther than inflate_m from every building)
    component: np.ndarray  # [H, W] int32: connected component of motion_free (0 = obstacle)
    main_component: int  # label of the largest component
    extent_m: float  # longer side of the footprints' bounding box
    name: str

    @property
    def buildings(self) -> np.ndarray:
        return self.image == 0


def rasterise(fp: Footprints, res_m: float, margin_m: float = MARGIN_M) -> tuple[np.ndarray, Grid]:
    """Footprints -> binary image ``[H, W] uint8`` (buildings 0, free 255) and its :class:`Grid`.

    Each polygon is filled with its holes in one ``cv2.fillPoly`` call (even-odd within a polygon), then the
    polygons are united, so a courtyard stays free while a neighbour overlapping it stays a building.
    """
    x0, y0, x1, y1 = fp.bbox
    grid = Grid(origin_x=x0 - margin_m, origin_y=y1 + margin_m, res=float(res_m),
                height=int(np.ceil((y1 - y0 + 2 * margin_m) / res_m)) + 1,
                width=int(np.ceil((x1 - x0 + 2 * margin_m) / res_m)) + 1)
    if grid.height * grid.width > 60_000_000:
        raise MapError(f"map {fp.name!r} would rasterise to {grid.width}x{grid.height} px at {res_m} m/px; "
                       f"use a coarser res_m or a smaller map")
    buildings = np.zeros((grid.height, grid.width), np.uint8)
    shift = 4  # sub-pixel vertices: OpenCV takes fixed-point coordinates with 4 fractional bits
    scratch = np.zeros_like(buildings)
    for poly in fp.polygons:
        rings = [np.round(grid.to_px(r) * (1 << shift)).astype(np.int32) for r in poly]
        lo = np.min([r.min(0) for r in rings], axis=0) >> shift
        hi = (np.max([r.max(0) for r in rings], axis=0) >> shift) + 2
        c0, r0 = max(int(lo[0]) - 1, 0), max(int(lo[1]) - 1, 0)
        c1, r1 = min(int(hi[0]) + 1, grid.width), min(int(hi[1]) + 1, grid.height)
        if c1 <= c0 or r1 <= r0:
            continue
        view = scratch[r0:r1, c0:c1]
        view[:] = 0
        offset = np.array([c0, r0], np.int32) << shift
        cv2.fillPoly(view, [r - offset for r in rings], 1, lineType=cv2.LINE_8, shift=shift)
        buildings[r0:r1, c0:c1] |= view
    image = np.where(buildings > 0, 0, 255).astype(np.uint8)
    return image, grid


def binarise(gray: np.ndarray, block_size: int = 51, offset: float = 10.0) -> np.ndarray:
    """Adaptive Gaussian thresholding (the paper's ``T(x, y)``): pixel free (255) when brighter than the
    Gaussian-weighted mean of its ``block_size`` neighbourhood minus ``offset``; dark buildings become 0.

    An image that is already binary (only 0 and 255) is returned as it is: thresholding would hollow out
    buildings larger than the block.
    """
    gray = np.asarray(gray)
    if gray.ndim != 2 or gray.dtype != np.uint8:
        raise MapError(f"a raster map must be a 2-D 8-bit grayscale image, got shape {gray.shape} {gray.dtype}")
    if np.isin(gray, (0, 255)).all():
        return gray.copy()
    if block_size < 3 or block_size % 2 == 0:
        raise MapError(f"threshold block size must be odd and >= 3, got {block_size}")
    return cv2.adaptiveThreshold(gray, 255, cv2.ADAPTIVE_THRESH_GAUSSIAN_C, cv2.THRESH_BINARY, block_size, offset)


def build_layers(image: np.ndarray, grid: Grid, inflate_m: float, extent_m: float, name: str) -> MapRaster:
    """Binary image -> clearance (distance transform), motion map (dilated obstacles) and its components.

    The raster's outer border counts as a wall, so nothing leaves the map.
    """
    free = (image > 0).astype(np.uint8)
    if free.all():
        raise MapError(f"map {name!r} has no building pixel (empty map)")
    if not free.any():
        raise MapError(f"map {name!r} has no free pixel")
    # Distance (pixels) from each free pixel to the nearest building pixel centre; 0 on buildings.
    dist_px = cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    clearance_m = (dist_px * grid.res).astype(np.float32)
    motion_free = clearance_m > inflate_m
    motion_free[0, :] = motion_free[-1, :] = motion_free[:, 0] = motion_free[:, -1] = False
    n_comp, component = cv2.connectedComponents(motion_free.astype(np.uint8), connectivity=8)
    if n_comp <= 1:
        raise MapError(f"map {name!r} has no space wide enough to move in (inflate_m = {inflate_m})")
    sizes = np.bincount(component.ravel(), minlength=n_comp)
    sizes[0] = 0
    return MapRaster(grid=grid, image=image, clearance_m=clearance_m, motion_free=motion_free,
                     component=component.astype(np.int32), main_component=int(np.argmax(sizes)),
                     extent_m=float(extent_m), name=name)


def raster_from_footprints(fp: Footprints, res_m: float, inflate_m: float) -> MapRaster:
    image, grid = rasterise(fp, res_m)
    return build_layers(image, grid, inflate_m, fp.extent_m, fp.name)


def raster_from_image(gray: np.ndarray, res_m: float, inflate_m: float, name: str,
                      block_size: int = 51, offset: float = 10.0) -> MapRaster:
    """A grayscale raster map; pixel (0, 0) is the north-west corner, y grows northwards from the bottom row."""
    image = binarise(gray, block_size, offset)
    h, w = image.shape
    grid = Grid(origin_x=0.0, origin_y=(h - 1) * res_m, res=float(res_m), height=h, width=w)
    blds = np.argwhere(image == 0)
    extent = float(max(np.ptp(blds[:, 0]), np.ptp(blds[:, 1])) * res_m) if len(blds) else 0.0
    return build_layers(image, grid, inflate_m, extent, name)
