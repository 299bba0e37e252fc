"""The project's exception hierarchy. The CLI turns any of these into one line and exit code 2."""


class MustaksheefError(Exception):
    """Base class of every error the toolkit raises on bad input."""


class PcdError(MustaksheefError):
    """A PCD file that cannot be read or a cloud that cannot be written."""


class OutputError(MustaksheefError):
    """An output location that cannot be written."""


class MapFileError(MustaksheefError):
    """A map.yaml + map.pgm pair that cannot be read."""
