"""Where a recording goes: the ``.rrd`` file, a running viewer, a served web viewer.

``sinks_from_args`` turns the ``--rerun``, ``--rerun-connect [ADDR]`` and ``--rerun-serve``
flags into a :class:`RerunSinks`; ``open_stream`` opens a
recording stream on those sinks.  Any of the three flags writes the file (the live sinks
come in addition to it, never instead).
"""

from __future__ import annotations

import os
import socket
import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import quote, urlsplit

import rerun as rr

from hybridpg_mj.errors import InputError
from hybridpg_mj.record.addresses import (  # noqa: F401  (DEFAULT_CONNECT re-exported)
    DEFAULT_CONNECT,
    DEFAULT_SERVE_GRPC_PORT,
    DEFAULT_SERVE_WEB_PORT,
    LOOPBACK,
    grpc_url,
)


@dataclass(frozen=True)
class RerunSinks:
    """The sinks of one recording."""

    file: Path | None
    """The ``.rrd`` file, written incrementally (None: no file)."""
    connect: str | None = None
    """gRPC URL of a running viewer or server to stream to (``rerun+http://HOST:PORT/proxy``)."""
    serve: bool = False
    """Host a gRPC server on loopback and a web viewer connected to it."""
    serve_grpc_port: int = DEFAULT_SERVE_GRPC_PORT
    """Port of the hosted gRPC server (only with ``serve``)."""
    serve_web_port: int = DEFAULT_SERVE_WEB_PORT
    """Port of the hosted web viewer (only with ``serve``)."""

    @property
    def enabled(self) -> bool:
        return self.file is not None or self.connect is not None or self.serve


def sinks_from_args(args, out_dir: Path) -> RerunSinks | None:
    """The sinks that ``rerun``, ``rerun_connect``, ``rerun_serve`` (attributes of ``args``)
    ask for, with the file at ``out_dir/recording.rrd``; None if none."""
    connect = getattr(args, "rerun_connect", None)
    serve = bool(getattr(args, "rerun_serve", False))
    if not (getattr(args, "rerun", False) or connect is not None or serve):
        return None
    return RerunSinks(file=Path(out_dir) / "recording.rrd",
                      connect=grpc_url(connect) if connect is not None else None, serve=serve)


def check_reachable(url: str, timeout_s: float = 2.0) -> None:
    """Raise ``ConnectionError`` (an ``OSError``) unless something listens at ``url``: an
    absent viewer would otherwise stall every flush while the SDK retries."""
    try:
        parts = urlsplit(url)
        host, port = parts.hostname or LOOPBACK, parts.port or 9876
    except ValueError as err:
        raise InputError(f"--rerun-connect {url!r} is not a URL ({err})") from None
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            pass
    except OSError:
        raise ConnectionError(f"no Rerun viewer or server listening at {url} (start one with "
                              f"`rerun`, or `rerun --serve-grpc --port {port}`)") from None


def check_free(port: int, what: str) -> None:
    """:class:`InputError` if ``port`` is taken on any interface (the web viewer binds them
    all; a second server on a taken port would fail in a background thread)."""
    for host in ("", LOOPBACK):
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
            try:
                sock.bind((host, port))
            except OSError:
                raise InputError(f"--rerun-serve: port {port} ({what}) is taken, by another "
                                 f"viewer or run; stop it or drop --rerun-serve") from None


class TeeStream:
    """One recording on two streams with the same recording id: the file stream, whose
    ``flush`` waits until the data is in the file, and the live stream (gRPC client and/or
    server), whose ``flush`` never waits, so a slow viewer cannot slow the search.  Every
    other ``RecordingStream`` method is called on both."""

    def __init__(self, streams: list[rr.RecordingStream], file_stream: bool):
        self.streams = streams
        self.file = streams[0] if file_stream else None
        self.web_url: str | None = None

    def __getattr__(self, name: str):
        methods = [getattr(s, name) for s in self.streams]

        def call(*args, **kwargs):
            return [m(*args, **kwargs) for m in methods][0]

        return call

    def flush(self, timeout_s: float = 10.0) -> None:
        for s in self.streams:
            s.flush(timeout_sec=timeout_s if s is self.file else 0.0)

    def disconnect(self) -> None:
        self.flush()
        for s in self.streams:
            s.disconnect()


def compact(path: Path | None, timeout_s: float = 300.0) -> bool:
    """Rewrite a finished recording with its chunks merged (``rerun rrd optimize``, which
    keeps the blueprint): the live recording flushes every iteration, one small chunk per
    entity each time, which the viewer is slow to load.  The optimized file is written
    beside it and renamed over it, so the recording is whole at every moment; if the
    ``rerun`` command is missing or fails, the file stays as it was.  Returns whether it
    was compacted."""
    import shutil
    import subprocess
    import sys

    from hybridpg_mj.interrupts import deferred

    if path is None or not Path(path).is_file():
        return False
    path = Path(path)
    tmp = path.with_name(f".{path.name}.optimized")
    exe = shutil.which("rerun")
    cmd = [exe] if exe else [sys.executable, "-m", "rerun_cli"]
    try:
        done = subprocess.run([*cmd, "rrd", "optimize", str(path), "-o", str(tmp)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                              timeout=timeout_s, check=False)
        if done.returncode != 0 or not tmp.is_file() or tmp.stat().st_size == 0:
            return False
        with deferred():
            os.replace(tmp, path)
        return True
    except (OSError, subprocess.SubprocessError):
        return False
    finally:
        if tmp.exists():
            tmp.unlink()


def open_stream(application_id: str, sinks: RerunSinks) -> TeeStream:
    """A recording on ``sinks`` (never spawns a native viewer); ``.web_url`` is the served web
    viewer's address when ``sinks.serve``.  Raises ``ConnectionError`` when nothing listens
    at ``sinks.connect``."""
    if sinks.connect is not None:
        check_reachable(sinks.connect)
    recording_id = str(uuid.uuid4())
    streams = []
    if sinks.file is not None:
        Path(sinks.file).parent.mkdir(parents=True, exist_ok=True)
        rec = rr.RecordingStream(application_id, recording_id=recording_id)
        rec.set_sinks(rr.FileSink(str(sinks.file)))
        streams.append(rec)
    live: list = []
    if sinks.connect is not None:
        live.append(rr.GrpcSink(sinks.connect))
    server = None
    if sinks.serve:
        check_free(sinks.serve_grpc_port, "gRPC server")
        check_free(sinks.serve_web_port, "web viewer")
        server = rr.GrpcServerSink(LOOPBACK, sinks.serve_grpc_port)
        live.append(server)
    if live:
        rec = rr.RecordingStream(application_id, recording_id=recording_id)
        rec.set_sinks(*live)
        streams.append(rec)
    if not streams:
        raise ValueError("RerunSinks with no sink")
    tee = TeeStream(streams, file_stream=sinks.file is not None)
    tee.send_recording_start_time_nanos(time.time_ns())  # one start time on both streams
    if server is not None:
        rr.serve_web_viewer(web_port=sinks.serve_web_port, open_browser=False,
                            connect_to=server.uri)
        tee.web_url = (f"http://{LOOPBACK}:{sinks.serve_web_port}/?url="
                       f"{quote(server.uri, safe='')}")
    return tee
