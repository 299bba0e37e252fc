"""Per-robot digitization: PCD I/O, occupancy grids, map fusion, trajectories, metrics.

Kept light on import: Open3D is imported by the modules that need it.
"""

from digitize.errors import MustaksheefError, PcdError

__all__ = ["MustaksheefError", "PcdError"]
