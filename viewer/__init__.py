"""The web viewer (viser): recorded missions and scans, or a PCD file alone (`load_run`, then
`play`: a `Replay`, a `ScanReplay`, a `CloudReplay` or a `MeshReplay`) and missions while they run
(`LiveView`).

Only the CLI imports this package; viser is imported here and nowhere else.
"""

from __future__ import annotations

from digitize.errors import MustaksheefError
from viewer.live import LiveView
from viewer.replay import (
    CloudRecording,
    CloudReplay,
    MeshRecording,
    MeshReplay,
    Recording,
    Replay,
    RunError,
    ScanRecording,
    ScanReplay,
    load_run,
    play,
)
from viewer.scene import Cloud, MissionScene

__all__ = ["Cloud", "CloudRecording", "CloudReplay", "LiveView", "MeshRecording", "MeshReplay",
           "MissionScene", "Recording", "Replay", "RunError", "ScanRecording", "ScanReplay",
           "ViewerError", "load_run", "play", "start_server"]


class ViewerError(MustaksheefError):
    """A host or port the viewer cannot serve on."""


def start_server(*, host: str = "127.0.0.1", port: int = 8080):
    """A viser server on `host` (this machine only by default; viser's own default is every
    interface) and `port`, or the next free one (0: any free one). Returns (server, its URL).
    ViewerError when the host is not this machine's or no port from `port` up is free (viser
    itself would wait forever)."""
    import contextlib
    import io

    import viser

    port = _free_port(host, port)
    with contextlib.redirect_stdout(io.StringIO()):   # its banner: we print our own line
        server = viser.ViserServer(host=host, port=port, verbose=False)
    # Metric maps: the viewer sends float32 points (see viewer.scene).
    return server, f"http://{host}:{server.get_port()}"


def _free_port(host: str, port: int) -> int:
    """The first port from `port` that `host` can listen on (0 stays 0: the OS picks)."""
    import errno
    import socket

    if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
        raise ViewerError(f"port must be a whole number from 0 to 65535, got {port!r}")
    try:
        family, _, _, _, address = socket.getaddrinfo(host, None, type=socket.SOCK_STREAM)[0]
    except (socket.gaierror, UnicodeError) as exc:
        raise ViewerError(f"host {host!r}: not an address or a name this machine knows "
                          f"({exc})") from None
    for candidate in [0] if port == 0 else range(port, 65536):
        with socket.socket(family, socket.SOCK_STREAM) as sock:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)   # as asyncio does
            try:
                sock.bind((address[0], candidate))
                return candidate
            except OSError as exc:
                if exc.errno not in (errno.EADDRINUSE, errno.EACCES):
                    raise ViewerError(f"host {host!r}: cannot listen there "
                                      f"({exc.strerror})") from None
    raise ViewerError(f"host {host!r}: no free port from {port} to 65535")
