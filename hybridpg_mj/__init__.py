"""hybridpg_mj: a MuJoCo benchmark of model-based warm starts for model-free policy search.

Rooms: ``plants`` (the systems), ``control`` (linearisation, LQR), ``rollout`` (batched
closed-loop cost), ``search`` (zeroth-order policy search), ``experiments`` (the paper's
figures, result directories and tables), ``record`` (Rerun logging), ``cli`` (``hybridpg``,
also ``python -m hybridpg_mj``), ``interrupts`` (Ctrl-C and SIGTERM as exceptions).
"""

__version__ = "0.1.0"
