"""A block-sparse CVXPY Parameter: the stage matrices of a horizon on one (shifted) block diagonal.

Stacking the N stage matrices A_k, B_k, E_k of a horizon into one sparse Parameter keeps a DPP
problem small (a few Parameters instead of 3N) and its compiled map sparse.
"""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import scipy.sparse as sp


class BlockParameter:
    """A Parameter holding ``count`` blocks (a x b) on a block diagonal shifted by ``offset`` blocks.

    Block k sits at block row k and block column k - offset (blocks falling outside are dropped).

    Args:
        count: the number of blocks.
        a: rows of a block.
        b: columns of a block.
        offset: the shift of the diagonal, in blocks (1: the subdiagonal).
        name: the Parameter's name.
    """

    def __init__(self, count: int, a: int, b: int, offset: int = 0, name: str = ""):
        nrow, ncol = count * a, count * b
        k, i, j = np.meshgrid(np.arange(count), np.arange(a), np.arange(b), indexing="ij")
        rows, cols = (k * a + i).ravel(), ((k - offset) * b + j).ravel()
        keep = (cols >= 0) & (cols < ncol)
        self.idx = (rows[keep], cols[keep])
        self.keep = keep
        self.shape = (nrow, ncol)
        self.param = cp.Parameter(self.shape, sparsity=self.idx, name=name)

    def data(self, blocks: np.ndarray) -> np.ndarray:
        """The nonzeros of ``blocks`` (count, a, b) in the Parameter's order; block k at block row k."""
        return np.ascontiguousarray(blocks).reshape(-1)[self.keep]

    def set(self, blocks: np.ndarray) -> None:
        """Give the Parameter the value of ``blocks`` (count, a, b)."""
        self.param.value_sparse = sp.coo_array((self.data(blocks), self.idx), shape=self.shape)
