"""Errors of the simulated world; all are MustaksheefError, so the CLI reports them in one line."""

from digitize.errors import MustaksheefError


class SceneError(MustaksheefError):
    """A scene file or a generated scene that is not a valid house."""


class RouteError(MustaksheefError):
    """A route the robot cannot follow."""


class ConfigError(MustaksheefError):
    """A configuration file or value that is not valid."""
