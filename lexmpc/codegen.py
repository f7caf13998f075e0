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

import numpy as np

from .errors import LexMPCError
from .qp import SolveOutcome

log = logging.getLogger("lexmpc")

#: embedded OSQP has no polishing: its tolerance bounds the accuracy of the first-step rows
#: (measured on the case study: 1e-7 gives rows to about 1e-9; 1e-8 costs 30 % more iterations)
CODEGEN_OSQP = {"eps_abs": 1e-7, "eps_rel": 1e-7, "max_iter": 20000}


def cache_root() -> Path:
    return Path(os.environ.get("LEXMPC_CACHE", Path.home() / ".cache" / "lexmpc")) / "codegen"


def problem_key(problem, extra: str = "") -> str:
    """A hash of what the generated code depends on: the problem's text (its structure and constants)."""
    text = str(problem) + "|" + "|".join(f"{p.name()}{p.shape}{p.sparse_idx is not None}" for p in problem.parameters())
    return hashlib.sha256((text + extra).encode()).hexdigest()[:16]


class CodegenQP:
    """A level problem solved by its CVXPYgen-generated OSQP (generated once, then loaded from the cache)."""

    def __init__(self, problem, variables: dict, constraints: list, settings: dict | None = None):
        try:
            import cvxpygen  # noqa: F401
        except ImportError as exc:
            raise LexMPCError(f"the codegen mode needs CVXPYgen ({exc}): pip install 'lexmpc[codegen]'") from None
        self.problem, self.variables = problem, variables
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
        self.res = None

    def set(self, param, value) -> None:
        name = param.name()
        setattr(self.updated, name, True)
        flat = np.ravel(value, order="F")
        setattr(self.params, name, float(flat[0]) if param.size == 1 else flat.tolist())

    def solve(self) -> SolveOutcome:
        m = self.module
        t0 = time.perf_counter()
        m.set_solver_default_settings()
        for key, value in self.settings.items():
            getattr(m, f"set_solver_{key}")(value)
        res = m.solve(self.updated, self.params)
        elapsed = time.perf_counter() - t0
        status = str(res.cpg_info.status)
        if status != "solved" or not np.all(np.isfinite(res.cpg_prim.u)):
            self.res = None
            return SolveOutcome(False, status.replace(" ", "_"), elapsed, f"generated OSQP: {status}")
        self.res = res
        return SolveOutcome(True, "optimal", elapsed)

    def value(self, var) -> np.ndarray:
        return np.asarray(getattr(self.res.cpg_prim, var.name()), dtype=float)

    def dual(self, constraint) -> np.ndarray:
        return np.asarray(getattr(self.res.cpg_dual, f"d{self.constraint_index[id(constraint)]}"), dtype=float)
