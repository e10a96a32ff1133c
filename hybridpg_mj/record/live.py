"""A recording written while the search runs: one call per iteration, flushed each time.

``LiveRecorder(sinks, config, application_id=..., groups=...)`` is a search progress
callback: each :class:`~hybridpg_mj.search.policy_search.Iteration` is logged at once on the
``iteration`` and ``samples`` timelines and flushed to every sink, so a viewer follows the
search live and a killed process leaves a file holding every iteration it finished (no
footer: ``rerun rrd verify --check-footers false`` accepts it, ``rerun rrd optimize`` adds
one).  ``finish()`` closes the sinks (the file gets its footer).

Entities, per group ``g`` of runs (e.g. a method), each holding one series per run
(``run i``), coloured by outcome (:data:`~hybridpg_mj.record.common.PALETTE`):

* ``runs/{g}/cost``: C(K_m) at eval_T (gap once a run failed); ``runs/{g}/grad_norm``;
  ``runs/{g}/samples``; ``runs/{g}/K/{i}_{j}``: the gain entry K_m[i, j];
* ``outcomes/{g}``: how many runs are in each outcome class at iteration m (``running`` /
  ``failed`` when the search reports no classes).

Properties: ``config`` (the dict given, exactly), ``versions``, ``verdict``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from hybridpg_mj.record.common import (
    OUTCOMES,
    PALETTE,
    finite_or_nan,
    legend_markdown,
    versions,
)
from hybridpg_mj.record.properties import send_properties
from hybridpg_mj.record.sinks import RerunSinks, open_stream

LIVE_CLASSES = ("running", "failed")
FLUSH_TIMEOUT_S = 5.0


class LiveRecorder:
    """Logs each search iteration as it happens; ``finish()`` closes the recording."""

    def __init__(self, sinks: RerunSinks, config: dict, *, application_id: str,
                 groups: Sequence[str], recording_name: str | None = None,
                 verdict: dict | None = None, blueprint: rrb.Blueprint | None = None,
                 run_labels: Sequence[str] | None = None):
        self.groups = list(groups)
        labels = np.array(self.groups)
        self.members = {g: np.flatnonzero(labels == g) for g in dict.fromkeys(self.groups)}
        self.run_labels = (list(run_labels) if run_labels is not None
                           else [f"run {i}" for i in range(len(self.groups))])
        self.rec = open_stream(application_id, sinks)
        self.web_url = self.rec.web_url
        self.sinks = sinks
        if blueprint is not None:
            self.rec.send_blueprint(blueprint)
        if recording_name is not None:
            self.rec.send_recording_name(recording_name)
        self.send_config(config, verdict)
        self.rec.log("legend", rr.TextDocument(legend_markdown(),
                                               media_type=rr.MediaType.MARKDOWN), static=True)
        self._classes: list[str] | None = None
        self._count_classes: tuple[str, ...] | None = None
        self._named = False
        self.iterations = 0
        self.flush()

    # ------------------------------------------------------------------ properties
    def send_config(self, config: dict, verdict: dict | None = None) -> None:
        """(Re)send the ``config``, ``versions`` and ``verdict`` properties; a later call
        must pass a superset of the keys (Rerun keeps a component until it is re-sent)."""
        props = {"config": config, "versions": {**versions(), **config.get("versions", {})}}
        if verdict is None:
            given = config.get("verdict")
            verdict = dict(given) if isinstance(given, dict) else {}
            if "criterion" in config:
                verdict["criterion"] = config["criterion"]
        if verdict:
            props["verdict"] = verdict
        send_properties(self.rec, props)

    # ------------------------------------------------------------------ per iteration
    def entities(self, group: str, p: int, n: int) -> list[str]:
        base = f"runs/{group}"
        return ([f"{base}/cost", f"{base}/grad_norm", f"{base}/samples"]
                + [f"{base}/K/{i}_{j}" for i in range(p) for j in range(n)])

    def _name_series(self, p: int, n: int) -> None:
        for g, idx in self.members.items():
            names = [self.run_labels[i] for i in idx]
            for path in self.entities(g, p, n):
                self.rec.log(path, rr.SeriesLines(names=names), static=True)
            counts = self._count_classes or LIVE_CLASSES
            self.rec.log(f"outcomes/{g}", rr.SeriesLines(
                names=list(counts), colors=[PALETTE[c] for c in counts]), static=True)
        self._named = True

    def set_classes(self, classes: Sequence[str], p: int, n: int) -> None:
        """Colour every run by its class (a key of PALETTE)."""
        classes = [c if c in PALETTE else "running" for c in classes]
        if classes == self._classes:
            return
        for g, idx in self.members.items():
            colors = [PALETTE[classes[i]] for i in idx]
            for path in self.entities(g, p, n):
                self.rec.log(path, rr.SeriesLines(colors=colors), static=True)
        self._classes = list(classes)

    def __call__(self, it) -> None:
        """Log one :class:`Iteration` (fields m, K, cost, grad_norm, samples, active and,
        when the search reports it, ``outcome``: one class name per run)."""
        m = int(it.m)
        K = np.asarray(it.K, dtype=float)
        runs, p, n = K.shape
        outcome = getattr(it, "outcome", None)
        active = np.asarray(it.active, dtype=bool)
        if self._count_classes is None:
            self._count_classes = OUTCOMES if outcome is not None else LIVE_CLASSES
        if not self._named:
            self._name_series(p, n)
        if outcome is not None:
            classes = [str(c) for c in outcome]
        else:
            classes = ["running" if a else "failed" for a in active]
        self.set_classes(classes, p, n)
        cost = finite_or_nan(it.cost)
        gnorm = finite_or_nan(it.grad_norm)
        samples = np.asarray(it.samples, dtype=float)
        rec = self.rec
        rec.set_time("iteration", sequence=m)
        for g, idx in self.members.items():
            rec.set_time("samples", sequence=int(samples[idx].max()))
            base = f"runs/{g}"
            rec.log(f"{base}/cost", rr.Scalars(cost[idx]))
            rec.log(f"{base}/grad_norm", rr.Scalars(gnorm[idx]))
            rec.log(f"{base}/samples", rr.Scalars(samples[idx]))
            for i in range(p):
                for j in range(n):
                    rec.log(f"{base}/K/{i}_{j}", rr.Scalars(K[idx, i, j]))
            got = [classes[i] for i in idx]
            rec.log(f"outcomes/{g}",
                    rr.Scalars([float(got.count(c)) for c in self._count_classes]))
        rec.reset_time()
        self.iterations = m + 1
        self.flush()

    # ------------------------------------------------------------------ closing
    def flush(self) -> None:
        """Push everything logged so far to the sinks (the file is then readable); a sink
        that failed (a full disk) is an ``OSError``: one line from the command line."""
        try:
            self.rec.flush(FLUSH_TIMEOUT_S)
        except RuntimeError as err:
            raise OSError(f"the Rerun recording could not be written ({err})") from None

    def finish(self) -> None:
        """Flush and close every sink (writes the file's footer)."""
        self.flush()
        self.rec.disconnect()
        self.notices = self.rec.lost()

    notices: list[str] = []
    """What the user should read about the sinks after :meth:`finish` (a lost stream)."""
