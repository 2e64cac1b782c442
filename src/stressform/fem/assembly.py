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
    """

    def __init__(self, element_dofs: np.ndarray, ndof: int):
        element_dofs = np.asarray(element_dofs, dtype=np.int64)
        m, k = element_dofs.shape
        self.element_dofs = element_dofs
        self.ndof = int(ndof)
        rows = np.repeat(element_dofs, k, axis=1).ravel()
        cols = np.tile(element_dofs, (1, k)).ravel()
        key = rows * self.ndof + cols
        unique_keys, self._slot = np.unique(key, return_inverse=True)
        self._slot = self._slot.ravel()
        self._nnz = unique_keys.size
        urows = unique_keys // self.ndof
        self.indices = (unique_keys % self.ndof).astype(np.int32 if self.ndof < 2**31 else np.int64)
        self.indptr = np.zeros(self.ndof + 1, dtype=self.indices.dtype)
        np.cumsum(np.bincount(urows, minlength=self.ndof), out=self.indptr[1:])

    def matrix(self, element_matrices: np.ndarray) -> sp.csr_matrix:
        """Sum ``element_matrices`` (m, k, k) into a CSR matrix (ndof, ndof) with this pattern."""
        data = np.bincount(self._slot, weights=np.asarray(element_matrices).ravel(), minlength=self._nnz)
        return sp.csr_matrix((data, self.indices, self.indptr), shape=(self.ndof, self.ndof))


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
