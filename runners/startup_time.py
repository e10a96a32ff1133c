"""Start-up time of the command line, measured side by side with a bare interpreter.

    python runners/startup_time.py [--repeats 15]

Runs ``python -c pass``, ``hybridpg --version``, ``hybridpg --help`` and ``hybridpg pendulum
--help`` in turn, ``--repeats`` times each (interleaved, so a busy machine slows all of them
alike), and prints the median wall time of each and its ratio to ``python -c pass``.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time

COMMANDS = {
    "python -c pass": [sys.executable, "-c", "pass"],
    "hybridpg --version": [sys.executable, "-m", "hybridpg_mj", "--version"],
    "hybridpg --help": [sys.executable, "-m", "hybridpg_mj", "--help"],
    "hybridpg pendulum --help": [sys.executable, "-m", "hybridpg_mj", "pendulum", "--help"],
}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=15, help="runs of each command")
    args = parser.parse_args()
    times: dict[str, list[float]] = {name: [] for name in COMMANDS}
    for _ in range(max(1, args.repeats)):
        for name, argv in COMMANDS.items():
            t0 = time.perf_counter()
            subprocess.run(argv, check=True, stdout=subprocess.DEVNULL)
            times[name].append(time.perf_counter() - t0)
    base = statistics.median(times["python -c pass"])
    print(f"{'command':<26} {'median s':>9} {'vs python -c pass':>18}")
    for name, ts in times.items():
        med = statistics.median(ts)
        print(f"{name:<26} {med:9.3f} {med / base:17.1f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
