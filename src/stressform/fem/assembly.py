"""Generic sparse assembly of element matrices and vectors.

Elements provide stacks of local matrices; assembly never knows which element it serves. The
sparsity pattern is computed once (``AssemblyPattern``) and re-used: optimizers that change only
the values (thickness, densities) call ``AssemblyPattern.matrix`` again without re-sorting indices.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp


class AssemblyPattern:
    """CSR pattern of a global matrix built from element DOF maps.

    Parameters
    ----------
    element_dofs : (m, k) int64
        Global DOF index of each local DOF of each element.
    ndof : int
        Number of global DOFs.

    When the DOF map is node-major (``node_dofs(elements, d)``, detected here) the pattern is built
    on node pairs (d*d times fewer keys to sort) and values are summed block-wise; otherwise entry by
    entry. Either way the pattern and the summation map are computed once and re-used by ``matrix``.
    """

    def __init__(self, element_dofs: np.ndarray, ndof: int):
        element_dofs = np.asarray(element_dofs, dtype=np.int64)
        m, k = element_dofs.shape
        self.ndof = int(ndof)
        self.shape = (m, k)
        self.block = _node_block_size(element_dofs, ndof)
        d = self.block
        nodes = element_dofs[:, ::d] // d
        nn = nodes.shape[1]
        n_rows = self.ndof // d
        rows = np.repeat(nodes, nn, axis=1).ravel()
        cols = np.tile(nodes, (1, nn)).ravel()
        keys, slot = np.unique(rows * n_rows + cols, return_inverse=True)
        self.n_blocks = keys.size
        idx_dtype = np.int32 if self.ndof < 2**31 - 1 else np.int64
        self.block_indices = (keys % n_rows).astype(idx_dtype)
        self.block_indptr = np.zeros(n_rows + 1, dtype=idx_dtype)
        np.cumsum(np.bincount(keys // n_rows, minlength=n_rows), out=self.block_indptr[1:])
        # summation operator: pattern slot <- element entry (one nonzero per column)
        self._sum = sp.csr_matrix((np.ones(slot.size), (slot.ravel(), np.arange(slot.size))),
                                  shape=(self.n_blocks, slot.size))

    def matrix(self, element_matrices: np.ndarray) -> sp.csr_matrix:
        """Sum ``element_matrices`` (m, k, k) into a CSR matrix (ndof, ndof) with this pattern."""
        m, k = self.shape
        d = self.block
        nn = k // d
        Ke = np.asarray(element_matrices, dtype=np.float64)
        if d == 1:
            data = self._sum @ Ke.reshape(-1)
            return sp.csr_matrix((data, self.block_indices, self.block_indptr), shape=(self.ndof, self.ndof))
        blocks = Ke.reshape(m, nn, d, nn, d).transpose(0, 1, 3, 2, 4).reshape(m * nn * nn, d * d)
        data = (self._sum @ blocks).reshape(self.n_blocks, d, d)
        bsr = sp.bsr_matrix((data, self.block_indices, self.block_indptr), shape=(self.ndof, self.ndof))
        return bsr.tocsr()


def _node_block_size(element_dofs: np.ndarray, ndof: int) -> int:
    """Largest d in (6, 3, 2) such that the DOF map is node-major with d DOFs per node, else 1."""
    m, k = element_dofs.shape
    for d in (6, 3, 2):
        if k % d or ndof % d:
            continue
        first = element_dofs[:, ::d]
        if np.all(first % d == 0) and np.array_equal(element_dofs.reshape(m, k // d, d),
                                                     first[:, :, None] + np.arange(d)):
            return d
    return 1


def assemble_matrix(element_matrices: np.ndarray, element_dofs: np.ndarray, ndof: int) -> sp.csr_matrix:
    """Global CSR matrix (ndof, ndof) from element matrices (m, k, k) and DOF maps (m, k)."""
    return AssemblyPattern(element_dofs, ndof).matrix(element_matrices)


def assemble_vector(element_vectors: np.ndarray, element_dofs: np.ndarray, ndof: int) -> np.ndarray:
    """Global vector (ndof,) from element vectors (m, k) and DOF maps (m, k)."""
    return np.bincount(np.asarray(element_dofs).ravel(), weights=np.asarray(element_vectors).ravel(),
                       minlength=ndof)


def node_dofs(elements: np.ndarray, dofs_per_node: int) -> np.ndarray:
    """DOF map (m, nn*dofs_per_node) of elements (m, nn): node-major, components inner."""
    elements = np.asarray(elements, dtype=np.int64)
    return (elements[:, :, None] * dofs_per_node + np.arange(dofs_per_node)).reshape(elements.shape[0], -1)
