"""hybridpg_mj: a MuJoCo benchmark of model-based warm starts for model-free policy search.

Rooms: ``plants`` (the systems), ``control`` (linearisation, LQR), ``rollout`` (batched
closed-loop cost), ``search`` (zeroth-order policy search), ``experiments`` (the paper's
figures), ``record`` (Rerun logging), ``cli``.
"""

__version__ = "0.1.0"
