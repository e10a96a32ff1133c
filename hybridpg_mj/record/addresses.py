"""Where a recording goes, as asked (:class:`Recording`), and where Rerun listens by default
(no ``rerun`` import: the command line's help reads these)."""

from __future__ import annotations

from dataclasses import dataclass

DEFAULT_CONNECT = "rerun+http://127.0.0.1:9876/proxy"
"""Rerun's own default gRPC address (a viewer started with ``rerun`` listens there)."""
DEFAULT_SERVE_GRPC_PORT = 9876
DEFAULT_SERVE_WEB_PORT = 9090
LOOPBACK = "127.0.0.1"


def grpc_url(addr: str) -> str:
    """``HOST:PORT`` or a full ``rerun+http://HOST:PORT/proxy`` URL, as the full URL."""
    if "://" in addr:
        return addr
    return f"rerun+http://{addr}/proxy"


@dataclass(frozen=True)
class Recording:
    """What a run is asked to record to (``--rerun``, ``--rerun-connect [ADDR]``,
    ``--rerun-serve``): any of them writes ``OUT/recording.rrd``, the live sinks come in
    addition (:func:`~hybridpg_mj.record.sinks.sinks_for` makes the sinks)."""

    file: bool = False
    """Write the ``.rrd`` file (implied by the others)."""
    connect: str | None = None
    """Stream live to a viewer at this address (``HOST:PORT`` or a URL)."""
    serve: bool = False
    """Serve the recording live on loopback (gRPC and a web viewer)."""

    @property
    def wanted(self) -> bool:
        """Anything to record."""
        return self.file or self.connect is not None or self.serve
