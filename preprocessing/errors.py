"""Errors of the preprocessing pipeline. Each message names the file, unit, target or pair at fault."""


class PrepError(ValueError):
    """Base class: bad input to the preprocessing pipeline."""


class MapError(PrepError):
    """A map file that cannot be used (missing parts, wrong geometry, empty, not an image)."""


class PlacementError(PrepError):
    """A unit or target placed where it cannot be (inside a building, off the map)."""


class UnreachableError(PrepError):
    """A target that no collision-free path reaches from a unit."""
