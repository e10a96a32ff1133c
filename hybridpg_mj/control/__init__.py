"""Control math: linear models of a plant and the LQR gain computed from them."""

from hybridpg_mj.control.linearize import fd_linearize, identify_least_squares, linearize
from hybridpg_mj.control.lqr import LQRError, LQRSolution, check_weights, is_stabilizable, lqr

__all__ = [
    "LQRError",
    "LQRSolution",
    "check_weights",
    "fd_linearize",
    "identify_least_squares",
    "is_stabilizable",
    "linearize",
    "lqr",
]
