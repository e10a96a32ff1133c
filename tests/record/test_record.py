"""Rerun recordings: the file verifies, opens on data, carries its config as properties, and
its K iterates are the run's."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

from hybridpg_mj.experiments.protocol import config_document
from hybridpg_mj.files.outdir import load_jsonl
from hybridpg_mj.record import read_properties
from hybridpg_mj.record.common import PALETTE

ENV = {**os.environ, "RERUN_ANALYTICS": "0"}


def rerun_cli() -> str:
    """The ``rerun`` binary itself (not the Python wrapper, so a kill reaches it)."""
    import rerun_cli as pkg

    exe = Path(pkg.__file__).with_name("rerun")
    return str(exe) if exe.exists() else "rerun"


def chunks(path: Path, store=None) -> dict[str, list]:
    out: dict[str, list] = {}
    reader = RrdReader(path)
    for chunk in reader.stream(store=store):
        out.setdefault(chunk.entity_path, []).append(chunk.to_record_batch())
    return out


def scalar_rows(batches: list, timeline: str = "iteration") -> tuple[np.ndarray, np.ndarray]:
    """(times, values) of an entity's Scalars rows, sorted by time; values ``(rows, k)``."""
    batches = [b for b in batches if "Scalars:scalars" in b.schema.names]
    t = np.concatenate([b.column(timeline).to_numpy() for b in batches])
    v = np.concatenate([np.array(b.column("Scalars:scalars").to_pylist(), dtype=float)
                        for b in batches])
    order = np.argsort(t, kind="stable")
    return t[order], v[order]


def static_value(batches: list, column: str):
    """The last static value of ``column`` among an entity's chunks."""
    values = [row for b in batches if column in b.schema.names
              for row in b.column(column).to_pylist() if row is not None]
    return values[-1]


def verify(path: Path, *flags: str) -> subprocess.CompletedProcess:
    return subprocess.run([rerun_cli(), "rrd", "verify", *flags, str(path)],
                          capture_output=True, text=True, env=ENV)


@pytest.fixture(scope="module")
def pendulum_rrd(tmp_path_factory):
    """A 2 + 2-run, 4-iteration experiment recorded live, as the CLI does, with its
    ``config.json`` and ``runs.jsonl``."""
    import dataclasses

    from hybridpg_mj.experiments import pendulum as pend
    from hybridpg_mj.jsonio import dumps
    from hybridpg_mj.record import PendulumRecorder, RerunSinks

    out = tmp_path_factory.mktemp("rec") / "res"
    config = pend.PendulumConfig(plant="cartpole-analytic", runs=2,
                                 search=dataclasses.replace(pend.PRESETS["default"](), M=4))
    recorder = PendulumRecorder.for_config(RerunSinks(file=out / "recording.rrd"), config)
    res = pend.run_pendulum(config, recorder)
    records = pend.run_records(res)
    (out / "config.json").write_text(dumps(config_document(pend.SPEC, res.config)))
    (out / "runs.jsonl").write_text("".join(dumps(r) + "\n" for r in records))
    recorder.finish(res, records, config_document(pend.SPEC, res.config))
    return out


def test_rrd_verifies(pendulum_rrd):
    proc = verify(pendulum_rrd / "recording.rrd")
    assert proc.returncode == 0, proc.stderr


def test_entity_tree_and_k_iterates_match_runs_jsonl(pendulum_rrd):
    ch = chunks(pendulum_rrd / "recording.rrd")
    for expected in ("/summary/hybrid/median", "/summary/model_free/p90", "/summary/k_star",
                     "/cartpole/lqr/geoms/cart", "/cartpole/hybrid/geoms/pole", "/cartpole/lqr/x",
                     "/cartpole/model_free/u", "/cartpole/lqr/tip_path", "/runs/hybrid/K/0_0",
                     "/runs/model_free/cost", "/runs/hybrid/outcome",
                     "/runs/model_free/grad_norm", "/outcomes/hybrid", "/legend"):
        assert expected in ch, expected
    runs = load_jsonl(pendulum_rrd / "runs.jsonl")
    for method in ("hybrid", "model_free"):
        mine = [r for r in runs if r["method"] == method]
        K_curve = np.stack([np.array(r["K_curve"]) for r in mine], axis=1)  # (M+1, runs, pn)
        for j in range(K_curve.shape[2]):
            its, K = scalar_rows(ch[f"/runs/{method}/K/0_{j}"])
            np.testing.assert_array_equal(its, np.arange(K_curve.shape[0]))
            np.testing.assert_array_equal(K, K_curve[:, :, j])
        # the samples timeline is the run's sample count
        samples, _ = scalar_rows(ch[f"/runs/{method}/cost"], "samples")
        assert samples[-1] == max(r["samples"] for r in mine)


def test_properties_read_back_equal_config_json(pendulum_rrd):
    props = read_properties(pendulum_rrd / "recording.rrd")
    saved = json.loads((pendulum_rrd / "config.json").read_text())
    assert props["config"] == saved and props["config"]["search"]["M"] == 4
    assert props["versions"]["rerun_sdk"]
    assert saved.get("versions", {}).items() <= props["versions"].items()
    assert "pendulum" in props["__recording"]["RecordingInfo:name"]


def test_blueprint_opens_on_iteration_timeline_with_data(pendulum_rrd):
    path = pendulum_rrd / "recording.rrd"
    reader = RrdReader(path)
    [bp] = reader.blueprints()
    bp_chunks = chunks(path, store=bp)
    timeline = [static_value(b, c) for e, b in bp_chunks.items() if e == "/time_panel"
                for c in b[0].schema.names if c.endswith(":timeline")]
    assert timeline and timeline[0][0] == "iteration"
    data = chunks(path)
    for entity in ("/runs/hybrid/cost", "/runs/model_free/K/0_1"):
        assert all("iteration" in b.schema.names and "samples" in b.schema.names
                   for b in data[entity] if "Scalars:scalars" in b.schema.names)


def test_runs_coloured_by_outcome(pendulum_rrd):
    runs = load_jsonl(pendulum_rrd / "runs.jsonl")
    ch = chunks(pendulum_rrd / "recording.rrd")
    for method in ("hybrid", "model_free"):
        mine = [r for r in runs if r["method"] == method]
        want = [PALETTE[r.get("outcome") or ("stabilised" if r["stabilised"] else "failed")]
                for r in mine]
        got = static_value(ch[f"/runs/{method}/cost"], "SeriesLines:colors")
        rgba = [[(c >> 24) & 255, (c >> 16) & 255, (c >> 8) & 255] for c in got]
        assert rgba == want


def test_live_grpc_receives_the_same_as_the_file(tmp_path):
    """A gRPC server on a free loopback port (``rerun --save``) receives what the file holds."""
    import socket
    import time
    from types import SimpleNamespace

    from hybridpg_mj.record import LiveRecorder, RerunSinks

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    received = tmp_path / "received.rrd"
    server = subprocess.Popen([rerun_cli(), "--bind", "127.0.0.1", "--port", str(port),
                               "--save", str(received)], env=ENV, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 15
        while True:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=0.5).close()
                break
            except OSError:
                assert time.monotonic() < deadline, "the gRPC server did not start"
                time.sleep(0.1)
        sinks = RerunSinks(file=tmp_path / "live.rrd",
                           connect=f"rerun+http://127.0.0.1:{port}/proxy")
        rec = LiveRecorder(sinks, {"a": 1, "b": {"c": [1.0, 2.0]}}, application_id="t",
                           groups=["h", "h", "m"])
        for m in range(4):
            rec(SimpleNamespace(m=m, K=np.full((3, 1, 2), float(m)), cost=np.array([1, 2, np.inf]),
                                grad_norm=np.ones(3), samples=np.full(3, 10 * m),
                                active=np.array([True, True, m < 2])))
        rec.finish()
        file_chunks = chunks(sinks.file)
        want = {e: scalar_rows(b)[1] for e, b in file_chunks.items()
                if any("Scalars:scalars" in x.schema.names for x in b)}
        assert len(want) == 2 * (3 + 2 + 1)
        deadline = time.monotonic() + 15
        while True:
            got = {}
            if received.exists():
                try:
                    got_chunks = chunks(received)
                    got = {e: scalar_rows(b)[1] for e, b in got_chunks.items()
                           if any("Scalars:scalars" in x.schema.names for x in b)}
                except Exception:
                    got = {}
            if set(got) == set(want) and all(
                    np.array_equal(got[e], want[e], equal_nan=True) for e in want):
                break
            assert time.monotonic() < deadline, sorted(set(want) ^ set(got))
            time.sleep(0.2)
        assert set(got_chunks) == set(file_chunks)
        assert read_properties(received) == read_properties(sinks.file)
    finally:
        server.kill()
        server.wait()


def test_connect_to_nothing_is_an_error(tmp_path):
    import socket

    from hybridpg_mj.record import LiveRecorder, RerunSinks

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # closed again: nothing listens
    from hybridpg_mj.errors import InputError

    with pytest.raises(InputError, match="no Rerun viewer"):
        LiveRecorder(RerunSinks(file=tmp_path / "x.rrd",
                                connect=f"rerun+http://127.0.0.1:{port}/proxy"),
                     {}, application_id="t", groups=["h"])


def test_flags():
    import argparse

    from hybridpg_mj.cli.flags import add_rerun_flags, recording
    from hybridpg_mj.record import sinks_for
    from hybridpg_mj.record.addresses import DEFAULT_CONNECT

    p = argparse.ArgumentParser()
    add_rerun_flags(p)

    def sinks(*argv: str):
        return sinks_for(recording(p.parse_args(list(argv))), Path("d"))

    assert sinks() is None
    s = sinks("--rerun")
    assert s.file == Path("d/recording.rrd") and s.connect is None and not s.serve
    s = sinks("--rerun-connect")
    assert s.connect == DEFAULT_CONNECT and s.file == Path("d/recording.rrd")
    s = sinks("--rerun-connect", "127.0.0.1:9999", "--rerun-serve")
    assert s.connect == "rerun+http://127.0.0.1:9999/proxy" and s.serve


KILLED = """
import sys, time
from types import SimpleNamespace
import numpy as np
from hybridpg_mj.record import LiveRecorder, RerunSinks

rec = LiveRecorder(RerunSinks(file=sys.argv[1]), {"x0": [0.8, 0.8], "search": {"M": 1000}},
                   application_id="killed", groups=["hybrid"] * 3 + ["model_free"] * 3)
for m in range(1000):
    rec(SimpleNamespace(m=m, K=np.full((6, 1, 4), float(m)), cost=np.arange(6.0) + m,
                        grad_norm=np.ones(6), samples=np.full(6, 100 * m),
                        active=np.ones(6, dtype=bool)))
    print(m, flush=True)
    time.sleep(0.02)
"""


def test_sigkilled_recording_verifies_and_holds_the_iterations(tmp_path):
    import signal

    path = tmp_path / "killed.rrd"
    proc = subprocess.Popen([sys.executable, "-c", KILLED, str(path)], stdout=subprocess.PIPE,
                            text=True, env=ENV)
    done = -1
    for line in proc.stdout:
        done = int(line)
        if done >= 5:
            break
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL
    # no footer (the process never got to write one); everything else verifies
    check = verify(path, "--check-footers", "false")
    assert check.returncode == 0, check.stderr
    ch = chunks(path)
    its, cost = scalar_rows(ch["/runs/model_free/cost"])
    assert its[0] == 0 and np.array_equal(its, np.arange(len(its))) and its[-1] >= done
    np.testing.assert_array_equal(cost[:, 0], its + 3.0)
    assert read_properties(path)["config"] == {"x0": [0.8, 0.8], "search": {"M": 1000}}
    # `rerun rrd optimize` adds the footer: then the strict check passes too
    fixed = tmp_path / "fixed.rrd"
    subprocess.run([rerun_cli(), "rrd", "optimize", str(path), "-o", str(fixed)], env=ENV,
                   capture_output=True, check=True)
    assert verify(fixed).returncode == 0


def test_synthetic_recording(tmp_path):
    import dataclasses

    from hybridpg_mj.experiments import synthetic as syn
    from hybridpg_mj.jsonio import jsonable
    from hybridpg_mj.record import synthetic_recording

    config = syn.SyntheticConfig(runs=2, search=dataclasses.replace(syn.default_search(), M=3))
    res = syn.run_synthetic(config)
    records, cfg = syn.run_records(res), config_document(syn.SPEC, res.config)
    path = tmp_path / "recording.rrd"
    synthetic_recording(res, syn.summary(res), cfg, path, records)
    assert verify(path).returncode == 0
    assert read_properties(path)["config"] == json.loads(json.dumps(jsonable(cfg)))
    ch = chunks(path)
    r = jsonable(records[-1])
    its, cost = scalar_rows(ch[f"/runs/{r['method']}/ell{r['ell_index']}/cost"])
    np.testing.assert_array_equal(its, np.arange(4))
    curve = np.array([np.nan if c is None else c for c in r["cost_curve"]])
    np.testing.assert_array_equal(cost[:, r["repeat"]], curve)


def test_a_silent_listener_or_a_dead_port_is_refused_before_the_run(tmp_path, capsys):
    """A socket that accepts connections and never answers (and a port nothing listens on):
    one line, exit 2, nothing written, within the handshake's bound."""
    import socket

    from hybridpg_mj.cli import main

    with socket.socket() as silent:
        silent.bind(("127.0.0.1", 0))
        silent.listen()  # the kernel accepts; nobody answers
        port = silent.getsockname()[1]
        for argv in (["pendulum", "--plant", "cartpole-analytic", "--runs", "1",
                      "--iterations", "1"], ["landscape", "--example", "1", "--quick"]):
            out = tmp_path / argv[0]
            assert main([*argv, "--quiet", "--rerun-connect", f"127.0.0.1:{port}", "--out",
                         str(out)]) == 2
            err = capsys.readouterr().err
            assert err.count("\n") == 1 and "no Rerun viewer or server answers" in err
            assert not out.exists()
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        dead = s.getsockname()[1]
    assert main(["landscape", "--example", "1", "--quick", "--quiet", "--rerun-connect",
                 f"127.0.0.1:{dead}", "--out", str(tmp_path / "l")]) == 2
    assert "no Rerun viewer or server answers" in capsys.readouterr().err


def test_the_served_viewer_listens_on_the_loopback_only_and_ends_with_the_run():
    import socket

    from hybridpg_mj.record.sinks import WebServer

    ports = []
    for _ in range(2):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            ports.append(s.getsockname()[1])
    server = WebServer(*ports)
    try:
        listening = _listening()
        for port in ports:
            assert listening.get(port) == {"127.0.0.1"}, listening.get(port)
    finally:
        server.close()
    assert not set(ports) & set(_listening())


def _listening() -> dict[int, set[str]]:
    """Port -> local addresses of every listening TCP socket (Linux's /proc/net/tcp{,6})."""
    import ipaddress

    out: dict[int, set[str]] = {}
    for name in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = Path(name).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            local, state = line.split()[1], line.split()[3]
            if state != "0A":  # LISTEN
                continue
            addr, port = local.split(":")
            raw = bytes.fromhex(addr)
            if len(raw) == 4:
                ip = str(ipaddress.IPv4Address(raw[::-1]))
            else:
                ip = str(ipaddress.IPv6Address(b"".join(raw[i:i + 4][::-1]
                                                        for i in range(0, 16, 4))))
            out.setdefault(int(port, 16), set()).add(ip)
    return out


@pytest.mark.parametrize("end", ["close", "kill -9"])
def test_the_served_viewer_ends_with_a_run_started_with_ctrl_c_ignored(end):
    """A run started in the background of a script (SIGINT ignored, inherited) or killed
    outright: the web viewer's server ends with it, whatever its end."""
    import socket
    import subprocess
    import sys
    import time

    ports = []
    for _ in range(2):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            ports.append(s.getsockname()[1])
    code = ("import os, signal, sys\n"
            "signal.signal(signal.SIGINT, signal.SIG_IGN)\n"
            "from hybridpg_mj.record.sinks import WebServer\n"
            f"s = WebServer({ports[0]}, {ports[1]})\n"
            "print('up', flush=True)\n"
            f"{'s.close()' if end == 'close' else 'sys.stdin.read()'}\n")
    proc = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "up"
    if end == "kill -9":
        assert set(ports) <= set(_listening())
        proc.kill()
    proc.wait(timeout=60)
    deadline = time.monotonic() + 30
    while set(ports) & set(_listening()):
        assert time.monotonic() < deadline, "the server outlived the run"
        time.sleep(0.1)
