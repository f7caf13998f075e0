"""QPs: solvers by name, every settings table, one resolution of mode + solver + settings, and the
solver paths (CVXPY, direct OSQP, generated code, dense) behind one backend protocol.

Nothing outside this package names a solver's settings or builds a solver path.
"""

from .backend import CvxpyBackend, QPBackend, SolveOutcome
from .block_parameter import BlockParameter
from .constraints import input_box
from .dense import DenseBackend, DenseQP
from .solver import MODE_SOLVERS, QPSolver, filter_solver, resolve, uses_condensed
from .solvers import check_solver, installed_solvers

__all__ = ["MODE_SOLVERS", "BlockParameter", "CvxpyBackend", "DenseBackend", "DenseQP", "QPBackend", "QPSolver",
           "SolveOutcome", "check_solver", "filter_solver", "input_box", "installed_solvers", "resolve",
           "uses_condensed"]
