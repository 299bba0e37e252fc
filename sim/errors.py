"""Errors of the simulated world; all are MustaksheefError, so the CLI reports them in one line."""

import numpy as np

from digitize.errors import MustaksheefError


class SceneError(MustaksheefError):
    """A scene file or a generated scene that is not a valid house."""


class RouteError(MustaksheefError):
    """A route the robot cannot follow."""


class ConfigError(MustaksheefError):
    """A configuration file or value that is not valid."""


def check_seed(seed, what: str = "seed", error: type[MustaksheefError] = ConfigError) -> int:
    """`seed` as an int, or `error`: numpy's generators take whole numbers >= 0 only."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise error(f"{what} must be a whole number >= 0, got {seed!r}")
    return int(seed)
