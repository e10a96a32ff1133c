"""Reference optima kept between runs: the jobs hand the user's cache to the experiments."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

from hybridpg_mj.experiments.common import OPTIMUM_MEMO
from hybridpg_mj.files.cache import DiskMemo, enabled


@contextlib.contextmanager
def optimum_memo(use: bool = True) -> Iterator[None]:
    """Within the block, reference optima are kept in and taken from the user's cache
    (:mod:`hybridpg_mj.files.cache`) when ``use`` and the environment allow it."""
    token = OPTIMUM_MEMO.set(DiskMemo() if enabled(not use) else None)
    try:
        yield
    finally:
        OPTIMUM_MEMO.reset(token)
