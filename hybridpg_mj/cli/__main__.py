"""``python -m hybridpg_mj.cli``: the same as ``hybridpg``."""

import sys

from hybridpg_mj.__main__ import main

sys.exit(main())
