"""``python -m hybridpg_mj`` and the ``hybridpg`` console script.

SIGTERM raises an exception from here on, and Ctrl-C or SIGTERM during the imports of the
command line's modules (numpy, MuJoCo) is held back until they are done, so that either prints
one line and exits 130 or 143 at any moment after the interpreter has started.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``hybridpg`` with ``argv`` (default: the process's); returns the exit status."""
    from hybridpg_mj.interrupts import deferred, report_interrupt, sigterm_raises

    try:
        with sigterm_raises():
            with deferred():  # an import cut short by a signal fails with an ImportError
                from hybridpg_mj.cli import main as cli_main
            return cli_main(argv)
    except BaseException as err:  # before hybridpg_mj.cli.main took over
        return report_interrupt(err)


if __name__ == "__main__":
    sys.exit(main())
