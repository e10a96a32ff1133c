"""Where a recording goes: the ``.rrd`` file, a running viewer, a served web viewer.

``sinks_for`` turns what the ``--rerun``, ``--rerun-connect [ADDR]`` and ``--rerun-serve``
flags ask for (a :class:`~hybridpg_mj.record.addresses.Recording`) into a
:class:`RerunSinks`; ``open_stream`` opens a recording stream on those sinks. Any of the
three flags writes the file (the live sinks come in addition to it, never instead).
"""

from __future__ import annotations

import os
import socket
import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import quote, urlsplit

# Rerun's SDK logs every failed flush of a lost live stream (hundreds of lines when a viewer
# goes away); the recording says so once instead (TeeStream.lost).  RUST_LOG set by the
# user wins.
os.environ.setdefault("RUST_LOG", "off")

import rerun as rr  # noqa: E402

from hybridpg_mj.errors import InputError
from hybridpg_mj.files import fs
from hybridpg_mj.record.addresses import (  # noqa: F401  (DEFAULT_CONNECT re-exported)
    DEFAULT_CONNECT,
    DEFAULT_SERVE_GRPC_PORT,
    DEFAULT_SERVE_WEB_PORT,
    LOOPBACK,
    Recording,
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


def sinks_for(recording: Recording, out_dir: Path) -> RerunSinks | None:
    """The sinks that ``recording`` asks for, with the file at ``out_dir/recording.rrd``;
    None if it asks for none."""
    if not recording.wanted:
        return None
    return RerunSinks(file=Path(out_dir) / "recording.rrd",
                      connect=None if recording.connect is None else grpc_url(recording.connect),
                      serve=recording.serve)


MAX_URL_CHARS = 2048
"""The longest ``--rerun-connect`` address accepted."""
HANDSHAKE_S = 3.0
"""How long a Rerun gRPC server may take to answer the connection's first frame."""
_H2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + b"\x00\x00\x00\x04\x00\x00\x00\x00\x00"
"""HTTP/2's client preface and an empty SETTINGS frame: a gRPC server answers with its own
SETTINGS frame (frame type 4) at once."""


def endpoint(url: str) -> tuple[str, int, bool]:
    """``(host, port, tls)`` of a Rerun gRPC URL; :class:`InputError` if it is not one."""
    if len(url) > MAX_URL_CHARS:
        raise InputError(f"--rerun-connect: the address has {len(url):,} characters (at most "
                         f"{MAX_URL_CHARS})")
    try:
        parts = urlsplit(url)
        host, port = parts.hostname, parts.port or 9876
        if parts.scheme not in ("rerun", "rerun+http", "rerun+https") or not host:
            raise ValueError("expected rerun+http://HOST:PORT/proxy or HOST:PORT")
        host.encode("idna")
    except (ValueError, UnicodeError) as err:
        raise InputError(f"--rerun-connect {url[:80]!r} is not a URL ({err})") from None
    return host, port, parts.scheme == "rerun+https"


def check_reachable(url: str, timeout_s: float = HANDSHAKE_S) -> None:
    """:class:`InputError` unless a gRPC server answers at ``url`` within ``timeout_s``: a
    TCP connection, then HTTP/2's preface, answered by the server's SETTINGS frame (a
    listener that accepts and never answers, or a dead port, is refused before the run: the
    SDK would otherwise stall or drop the stream without a word)."""
    host, port, tls = endpoint(url)
    try:
        with socket.create_connection((host, port), timeout=timeout_s) as sock:
            sock.settimeout(timeout_s)
            if tls:
                import ssl

                ctx = ssl.create_default_context()
                ctx.set_alpn_protocols(["h2"])
                with ctx.wrap_socket(sock, server_hostname=host) as tsock:
                    return _settings(tsock, url)
            _settings(sock, url)
    except InputError:
        raise
    except (OSError, UnicodeError) as err:
        why = "no answer" if isinstance(err, TimeoutError) else (err.strerror or str(err))
        raise InputError(f"--rerun-connect: no Rerun viewer or server answers at {url} "
                         f"({why} within {timeout_s:g} s; start one with `rerun`, or `rerun "
                         f"--serve-grpc --port {port}`)") from None


def _answers(url: str) -> bool:
    try:
        check_reachable(url, timeout_s=1.0)
    except InputError:
        return False
    return True


def _settings(sock: socket.socket, url: str) -> None:
    sock.sendall(_H2_PREFACE)
    head = b""
    while len(head) < 9:
        chunk = sock.recv(9 - len(head))
        if not chunk:
            raise ConnectionResetError(0, "the connection was closed")
        head += chunk
    if head[3] != 4:  # not a SETTINGS frame: not an HTTP/2 (gRPC) server
        raise InputError(f"--rerun-connect: {url} answers, but not as a gRPC server (a Rerun "
                         f"viewer or `rerun --serve-grpc`)")


def check_free(port: int, what: str) -> None:
    """:class:`InputError` if ``port`` is taken on any interface (a second server on a taken
    port would fail in a background thread)."""
    for host in ("", LOOPBACK):
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
            try:
                sock.bind((host, port))
            except OSError:
                raise InputError(f"--rerun-serve: port {port} ({what}) is taken, by another "
                                 f"viewer or run; stop it or drop --rerun-serve") from None


def rerun_command() -> list[str]:
    """The ``rerun`` command line tool that ships with the SDK: its binary itself where the
    package has it (no Python wrapper between it and a signal), else the ``rerun`` on the
    path or ``python -m rerun_cli``."""
    import importlib.util
    import shutil
    import sys

    spec = importlib.util.find_spec("rerun_cli")
    if spec is not None and spec.submodule_search_locations:
        binary = Path(list(spec.submodule_search_locations)[0]) / "rerun"
        if binary.is_file() and os.access(binary, os.X_OK):
            return [str(binary)]
    exe = shutil.which("rerun")
    return [exe] if exe else [sys.executable, "-m", "rerun_cli"]


_WATCHDOG = """
import os, signal, subprocess, sys, time
parent = os.getppid()
signal.signal(signal.SIGINT, signal.SIG_DFL)  # ignored in a background job: not for rerun
child = subprocess.Popen(sys.argv[1:], start_new_session=True)
def stop(*_):
    for sig, wait in ((signal.SIGINT, 5), (signal.SIGKILL, 5)):  # rerun ignores SIGTERM
        try:
            os.killpg(child.pid, sig)  # its process group: a wrapper's child too
            child.wait(timeout=wait)
            break
        except (ProcessLookupError, subprocess.TimeoutExpired):
            continue
    sys.exit(0)
signal.signal(signal.SIGTERM, stop)
while child.poll() is None and os.getppid() == parent:
    time.sleep(0.2)
stop()
"""
"""Runs a command until it ends or the process that started this one is gone."""


class WebServer:
    """``rerun --serve-web --bind 127.0.0.1``: a gRPC server and the web viewer's HTTP
    server, both on the loopback only (the SDK's ``serve_web_viewer`` takes no bind
    address and listens on every interface), as a child process that ends with the run."""

    def __init__(self, grpc_port: int, web_port: int, timeout_s: float = 30.0):
        import subprocess

        check_free(grpc_port, "gRPC server")
        check_free(web_port, "web viewer")
        self.url = f"rerun+http://{LOOPBACK}:{grpc_port}/proxy"
        self.web_url = f"http://{LOOPBACK}:{web_port}/?url={quote(self.url, safe='')}"
        import atexit
        import sys

        command = [*rerun_command(), "--serve-web", "--bind", LOOPBACK, "--port",
                   str(grpc_port), "--web-viewer-port", str(web_port)]
        # through a watchdog that ends the server when this process is gone, however it ends
        self.proc = subprocess.Popen([sys.executable, "-c", _WATCHDOG, *command],
                                     stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                     stderr=subprocess.DEVNULL)
        atexit.register(self.close)
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                check_reachable(self.url, timeout_s=1.0)
                with socket.create_connection((LOOPBACK, web_port), timeout=1.0):
                    break
            except (InputError, OSError):
                if self.proc.poll() is not None or time.monotonic() > deadline:
                    self.close()
                    raise InputError(f"--rerun-serve: `rerun --serve-web` did not start on "
                                     f"{LOOPBACK}:{grpc_port} and :{web_port}") from None
                time.sleep(0.1)

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except Exception:  # noqa: BLE001  (it did not stop: it is killed)
                self.proc.kill()
                self.proc.wait()


class TeeStream:
    """One recording on two streams with the same recording id: the file stream, whose
    ``flush`` waits until the data is in the file, and the live stream (gRPC client and/or
    server), whose ``flush`` never waits, so a slow viewer cannot slow the search.  Every
    other ``RecordingStream`` method is called on both."""

    def __init__(self, streams: list[rr.RecordingStream], file_stream: bool,
                 server: WebServer | None = None):
        self.streams = streams
        self.file = streams[0] if file_stream else None
        self.web_url: str | None = None
        self.server = server
        self.connect_urls: list[str] = []

    def __getattr__(self, name: str):
        methods = [getattr(s, name) for s in self.streams]

        def call(*args, **kwargs):
            return [m(*args, **kwargs) for m in methods][0]

        return call

    def flush(self, timeout_s: float = 10.0) -> None:
        for s in self.streams:
            s.flush(timeout_sec=timeout_s if s is self.file else 0.0)

    def disconnect(self) -> None:
        try:
            self.flush()
            for s in self.streams:
                s.disconnect()
        finally:
            if self.server is not None:
                self.server.close()

    def lost(self) -> list[str]:
        """One line per live stream whose viewer no longer answers (it went away during the
        run; the file recording is whole): Rerun's own log lines are silenced."""
        return [f"the live stream to {url} was cut: nothing answers there any more (the "
                f"recording file is complete)" for url in self.connect_urls
                if not _answers(url)]


def compact(path: Path | None, timeout_s: float = 300.0) -> bool:
    """Rewrite a finished recording with its chunks merged (``rerun rrd optimize``, which
    keeps the blueprint): the live recording flushes every iteration, one small chunk per
    entity each time, which the viewer is slow to load.  The optimized file is written
    beside it and renamed over it, so the recording is whole at every moment; if the
    ``rerun`` command is missing or fails, the file stays as it was.  Returns whether it
    was compacted."""
    import subprocess

    from hybridpg_mj.interrupts import deferred

    if path is None or not Path(path).is_file():
        return False
    path = Path(path)
    tmp = path.with_name(fs.temp_name(path.name))
    cmd = rerun_command()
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
    viewer's address when ``sinks.serve``.  :class:`InputError` when nothing answers at
    ``sinks.connect`` or the web viewer cannot start."""
    if sinks.connect is not None:
        check_reachable(sinks.connect)
    server = WebServer(sinks.serve_grpc_port, sinks.serve_web_port) if sinks.serve else None
    recording_id = str(uuid.uuid4())
    streams = []
    if sinks.file is not None:
        fs.make_dir(Path(sinks.file).parent)
        rec = rr.RecordingStream(application_id, recording_id=recording_id)
        rec.set_sinks(rr.FileSink(str(sinks.file)))
        streams.append(rec)
    live = [rr.GrpcSink(url) for url in (sinks.connect, server and server.url) if url]
    if live:
        rec = rr.RecordingStream(application_id, recording_id=recording_id)
        rec.set_sinks(*live)
        streams.append(rec)
    if not streams:
        raise ValueError("RerunSinks with no sink")
    tee = TeeStream(streams, file_stream=sinks.file is not None, server=server)
    tee.connect_urls = [sinks.connect] if sinks.connect is not None else []
    tee.send_recording_start_time_nanos(time.time_ns())  # one start time on both streams
    if server is not None:
        tee.web_url = server.web_url
    return tee
