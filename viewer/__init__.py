"""The web viewer (viser): recorded runs (`Replay`) and missions while they run (`LiveView`).

Only the CLI imports this package; viser is imported here and nowhere else.
"""

from __future__ import annotations

from viewer.live import LiveView
from viewer.replay import Recording, Replay, RunError, load_run
from viewer.scene import Cloud, MissionScene

__all__ = ["Cloud", "LiveView", "MissionScene", "Recording", "Replay", "RunError", "load_run",
           "start_server"]


def start_server(*, host: str = "127.0.0.1", port: int = 8080):
    """A viser server on `host` (this machine only by default; viser's own default is every
    interface) and `port`, or the next free one. Returns (server, its URL)."""
    import contextlib
    import io

    import viser

    with contextlib.redirect_stdout(io.StringIO()):   # its banner: we print our own line
        server = viser.ViserServer(host=host, port=port, verbose=False)
    # Metric maps: the viewer sends float32 points (see viewer.scene).
    return server, f"http://{host}:{server.get_port()}"
