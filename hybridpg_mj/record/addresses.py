"""Where Rerun listens by default (no ``rerun`` import: the command line's help reads these)."""

from __future__ import annotations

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
