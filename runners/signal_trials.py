"""Signals in the write phase, in-process: none is swallowed and nothing is half-written.

    python runners/signal_trials.py [--trials 200] [--experiment landscape]

Computes one small result, then writes it ``--trials`` times through the job
(``run_experiment``) into a fresh directory, with SIGINT or SIGTERM (alternating) sent to
the process at a uniform random moment while the report writes its files.  A trial passes
when the job raises ``KeyboardInterrupt`` / ``Terminated`` (the command line's 130 / 143)
and the output directory does not exist (nor anything beside it); it is *swallowed* when
the job returns normally.  Prints the counts.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import signal
import tempfile
import threading
import time
from pathlib import Path

try:  # the project and its dependencies (the README's set-up); --help needs neither
    import numpy as np

    from hybridpg_mj import experiments, report
    from hybridpg_mj.experiments.protocol import build_config
    from hybridpg_mj.interrupts import Terminated, sigterm_raises
    from hybridpg_mj.jobs.run import run_experiment
except ImportError as err:
    MISSING: ImportError | None = err
else:
    MISSING = None

TINY = {"landscape": {"quick": True, "example": 1},
        "pendulum": {"plant": "cartpole-analytic", "runs": 2, "search": {"M": 2},
                     "init_batch": 512}}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=200, help="signalled writes")
    parser.add_argument("--experiment", choices=sorted(TINY), default="landscape")
    args = parser.parse_args()
    if MISSING is not None:
        parser.exit(2, f"{parser.prog}: error: {MISSING}; see the README's set-up\n")
    # a shell starts background jobs with SIGINT ignored: the trials need Python's handler
    signal.signal(signal.SIGINT, signal.default_int_handler)
    exp = experiments.load(args.experiment)
    config = build_config(exp, "default", [TINY[args.experiment]])
    result = exp.run(config, None)
    cached = dataclasses.replace(exp, run=lambda c, p: result)
    module = report.load(args.experiment)
    real_write = module.write
    root = Path(tempfile.mkdtemp(prefix="signal-trials-"))
    t0 = time.perf_counter()
    run_experiment(cached, config, root / "timing")
    duration = time.perf_counter() - t0
    rng = np.random.default_rng(0)
    counts = {"interrupted": 0, "swallowed": 0, "left files": 0}
    for k in range(args.trials):
        sig = signal.SIGINT if k % 2 == 0 else signal.SIGTERM
        timer = threading.Timer(float(rng.uniform(0, duration)), os.kill, (os.getpid(), sig))

        def write(res, d, timer=timer):
            timer.start()
            out = real_write(res, d)
            timer.join()  # the signal always lands while the files are being written
            return out

        module.write = write
        out = root / f"trial-{k}"
        try:
            with sigterm_raises():
                run_experiment(cached, config, out)
            counts["swallowed"] += 1
        except (KeyboardInterrupt, Terminated):
            counts["interrupted"] += 1
        finally:
            module.write = real_write
        left = [p.name for p in root.iterdir() if p.name.startswith((f"trial-{k}",
                                                                        f".trial-{k}."))]
        counts["left files"] += bool(left)
    print(f"{args.trials} trials ({args.experiment}, write phase ~{duration:.2f} s): "
          + ", ".join(f"{k} {v}" for k, v in counts.items()))
    return 0 if counts["swallowed"] == 0 and counts["left files"] == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
