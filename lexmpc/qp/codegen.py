"""Generated C solvers for the MPC levels (the ``codegen`` mode), through CVXPYgen (optional extra).

CVXPYgen turns a DPP problem into C code (the parameter-to-data map and an embedded OSQP) and a Python
extension. Generating and compiling takes tens of seconds per level, so the result is cached on disk,
keyed by everything the generated code depends on (the problem's structure and its constants), and a
later run imports it directly. ``CodegenQP`` writes parameter values straight into the extension's
parameter struct and reads the solution and the terminal multipliers back.

Cache: ``$LEXMPC_CACHE`` or ``~/.cache/lexmpc``, one folder per level problem.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib
import io
import logging
import os
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import cvxpy as cp
import numpy as np

from ..exceptions import MissingExtraError, describe
from .backend import SolveOutcome, failed
from .block_parameter import BlockParameter
from .settings import CODEGEN_OSQP

log = logging.getLogger("lexmpc")


def cache_root() -> Path:
    """The folder of the generated solvers."""
    return Path(os.environ.get("LEXMPC_CACHE", Path.home() / ".cache" / "lexmpc")) / "codegen"


def problem_key(problem: cp.Problem, extra: str = "") -> str:
    """A hash of what the generated code depends on: the problem's text (its structure and constants)."""
    text = str(problem) + "|" + "|".join(f"{p.name()}{p.shape}{p.sparse_idx is not None}" for p in problem.parameters())
    return hashlib.sha256((text + extra).encode()).hexdigest()[:16]


def require_cvxpygen() -> None:
    """Refuse, with the install command, when CVXPYgen (the extra ``codegen``) is missing."""
    try:
        import cvxpygen  # noqa: F401
    except ImportError:
        raise MissingExtraError("cvxpygen", "codegen", "the codegen mode") from None


class CodegenQP:
    """A problem solved by its CVXPYgen-generated OSQP (generated once, then loaded from the cache).

    Args:
        problem: the DPP problem (its Parameters valued).
        constraints: its constraints in the order CVXPYgen numbers their multipliers.
        settings: the embedded OSQP's settings.
    """

    def __init__(self, problem: cp.Problem, constraints: list, settings: dict | None = None):
        require_cvxpygen()
        self.problem = problem
        self.constraint_index = {id(c): i for i, c in enumerate(constraints)}
        key = problem_key(problem)
        root = cache_root()
        name = f"lexmpc_cg_{key}"
        folder = root / name
        self.generated = False
        t0 = time.perf_counter()
        if not (folder / "cpg_solver.py").is_file():
            from cvxpygen import cpg
            root.mkdir(parents=True, exist_ok=True)
            log.warning("generating a C solver for an MPC level (once; cached in %s)", folder)
            # CVXPYgen imports what it generates by the folder's name: generate from inside the cache
            with contextlib.chdir(root), contextlib.redirect_stdout(io.StringIO()), warnings.catch_warnings():
                warnings.filterwarnings("ignore", message="Reading from a sparse CVXPY", category=RuntimeWarning)
                # a prefix of its own keeps the C++ types of several generated solvers apart in one process
                cpg.generate_code(problem, code_dir=name, solver="OSQP", prefix=f"cg{key}_", wrapper=True)
            self.generated = True
        if str(root) not in sys.path:
            sys.path.insert(0, str(root))
        self.module = importlib.import_module(f"{name}.cpg_module")
        self.setup_time = time.perf_counter() - t0
        prefix = f"cg{key}__"                    # CVXPYgen names the Python types after the prefix
        self.params = getattr(self.module, prefix + "cpg_params")()
        self.updated = getattr(self.module, prefix + "cpg_updated")()
        self.settings = dict(CODEGEN_OSQP if settings is None else settings)
        self.res: Any = None

    def set(self, param: cp.Parameter, value: Any) -> None:
        """Write a parameter's value into the extension's parameter struct."""
        name = param.name()
        setattr(self.updated, name, True)
        flat = np.ravel(value, order="F")
        setattr(self.params, name, float(flat[0]) if param.size == 1 else flat.tolist())

    def set_block(self, block: BlockParameter, blocks: np.ndarray) -> None:
        """Write a block-sparse Parameter's nonzeros."""
        self.set(block.param, block.data(blocks))

    def solve(self) -> SolveOutcome:
        """Solve with the generated code; never raises on a failure."""
        m = self.module
        t0 = time.perf_counter()
        try:
            m.set_solver_default_settings()
            for key, value in self.settings.items():
                getattr(m, f"set_solver_{key}")(value)
            res = m.solve(self.updated, self.params)
            status = str(res.cpg_info.status)
            finite = all(np.all(np.isfinite(np.asarray(getattr(res.cpg_prim, name), dtype=float)))
                         for name in ("u", "x"))
        except Exception as exc:
            self.res = None
            return failed("solver_error", t0, describe(exc))
        if status != "solved" or not finite:
            self.res = None
            return failed(status.replace(" ", "_") if status != "solved" else "non_finite", t0,
                          f"generated OSQP: {status}")
        self.res = res
        return SolveOutcome(True, "optimal", time.perf_counter() - t0)

    def value(self, var: cp.Variable) -> np.ndarray:
        """A variable's value."""
        return np.asarray(getattr(self.res.cpg_prim, var.name()), dtype=float)

    def dual(self, constraint: cp.Constraint) -> np.ndarray:
        """A constraint's multiplier."""
        return np.asarray(getattr(self.res.cpg_dual, f"d{self.constraint_index[id(constraint)]}"), dtype=float)
