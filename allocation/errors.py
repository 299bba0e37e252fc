"""Errors of the allocation package (numpy, scipy and OpenCV only, so not tied to the rest of the
toolkit), and the check of a point its inputs share."""

import numpy as np


class AllocationError(ValueError):
    """Input the allocator cannot work with: it says which input and what is wrong."""


def finite_point(xy) -> np.ndarray | None:
    """xy as a float (2,) array, or None when it is not a finite (x, y)."""
    try:
        p = np.asarray(xy, dtype=np.float64)
    except (TypeError, ValueError):
        return None
    return p if p.shape == (2,) and np.isfinite(p).all() else None
