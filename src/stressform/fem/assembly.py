"""Generic sparse assembly of element matrices and vectors.

Elements provide stacks of local matrices; assembly never knows which element it serves. The
sparsity pattern is computed once (``AssemblyPattern``) and re-used: optimizers that change only
the values (thickness, densities) call ``AssemblyPattern.matrix`` again without re-sorting indices.
"""

from __future__ import annotations

import numba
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
    on node pairs (d*d times fewer keys to sort); otherwise entry by entry (d = 1). The pattern and
    each element entry's place in the CSR data are computed once; ``matrix`` only scatters values
    (compiled, node rows in parallel, no sorting).
    """

    def __init__(self, element_dofs: np.ndarray, ndof: int):
        element_dofs = np.asarray(element_dofs, dtype=np.int64)
        m, k = element_dofs.shape
        self.ndof = int(ndof)
        self.shape = (m, k)
        self.block = _node_block_size(element_dofs, ndof)
        d = self.block
        nodes = np.ascontiguousarray(element_dofs[:, ::d] // d)
        nn = nodes.shape[1]
        n_rows = self.ndof // d
        idx_dtype = np.int32 if self.ndof < 2**31 - 1 else np.int64
        # node -> elements incidence (CSR), then each node's sorted neighbours and each element
        # node pair's slot, in compiled loops (the classic FE sparsity build, O(m nn^2))
        order = np.argsort(nodes.ravel(), kind="stable")
        inc_ptr = np.zeros(n_rows + 1, dtype=np.int64)
        np.cumsum(np.bincount(nodes.ravel(), minlength=n_rows), out=inc_ptr[1:])
        block_indptr, block_indices = _node_graph(nodes, order // nn, inc_ptr, n_rows)
        self._inc_ptr, self._inc = inc_ptr, order.astype(np.int64)
        self._slot = _element_slots(nodes, block_indptr, block_indices)
        self.n_blocks = int(block_indptr[-1])
        self.block_indices = block_indices.astype(idx_dtype)
        self.block_indptr = block_indptr.astype(idx_dtype)
        self._block_indptr = block_indptr
        # the DOF-level CSR structure, once: each d x d block expands row-major (as bsr.tocsr does)
        self.indptr, self.indices = _expand_blocks(block_indptr, block_indices, d, idx_dtype(0))
        self.nnz = int(self.indptr[-1])

    def matrix(self, element_matrices: np.ndarray) -> sp.csr_matrix:
        """Sum ``element_matrices`` (m, k, k) into a CSR matrix (ndof, ndof) with this pattern."""
        m, k = self.shape
        Ke = np.ascontiguousarray(element_matrices, dtype=np.float64).reshape(m, k, k)
        data = np.zeros(self.nnz)
        _gather_rows(Ke, self._inc_ptr, self._inc, self._slot, self._block_indptr, self.block, data)
        return sp.csr_matrix((data, self.indices, self.indptr), shape=(self.ndof, self.ndof))

    def combination_data(self, first: np.ndarray, first_scale: np.ndarray, second: np.ndarray,
                         second_scale: np.ndarray) -> np.ndarray:
        """CSR data (nnz,) of ``sum_e a_e A_e + b_e B_e`` for element matrices ``A, B`` (m, k, k) and
        per-element scales ``a, b`` (m,), without forming the scaled element matrices (a shell's
        ``t Km + t^3 Kb`` at 278k elements is 0.7 GB per temporary)."""
        m, k = self.shape
        A = np.ascontiguousarray(first, dtype=np.float64).reshape(m, k, k)
        B = np.ascontiguousarray(second, dtype=np.float64).reshape(m, k, k)
        a = np.ascontiguousarray(first_scale, dtype=np.float64).reshape(m)
        b = np.ascontiguousarray(second_scale, dtype=np.float64).reshape(m)
        data = np.zeros(self.nnz)
        _gather_rows_combination(A, a, B, b, self._inc_ptr, self._inc, self._slot, self._block_indptr,
                                 self.block, data)
        return data

    def restriction(self, keep: np.ndarray) -> "RestrictedPattern":
        """The pattern of the submatrix ``K[keep][:, keep]`` (``keep`` (r,) sorted DOF indices, e.g.
        the free DOFs), with the positions of its entries in this pattern's data, computed once."""
        keep = np.asarray(keep, dtype=np.int64)
        marker = sp.csr_matrix((np.arange(1, self.nnz + 1, dtype=np.float64), self.indices, self.indptr),
                               shape=(self.ndof, self.ndof))
        sub = marker[keep][:, keep].tocsr()
        sub.sort_indices()
        return RestrictedPattern(sub.data.astype(np.int64) - 1, sub.indices, sub.indptr, len(keep))


class RestrictedPattern:
    """Submatrix pattern of an :class:`AssemblyPattern` (see ``AssemblyPattern.restriction``):
    ``matrix(data)`` picks the submatrix out of full CSR ``data`` (nnz,) with one gather."""

    def __init__(self, take: np.ndarray, indices: np.ndarray, indptr: np.ndarray, n: int):
        self.take, self.indices, self.indptr, self.n = take, indices, indptr, int(n)

    def matrix(self, data: np.ndarray) -> sp.csr_matrix:
        """The (n, n) CSR submatrix of the full matrix whose CSR data is ``data``."""
        return sp.csr_matrix((data[self.take], self.indices, self.indptr), shape=(self.n, self.n))


@numba.njit(cache=True)
def _node_graph(nodes, elem_of, inc_ptr, n_rows):
    """Sorted neighbour lists of every node (CSR indptr, indices) from element connectivity."""
    nn = nodes.shape[1]
    marker = np.full(n_rows, -1, dtype=np.int64)
    counts = np.zeros(n_rows + 1, dtype=np.int64)
    for i in range(n_rows):
        for t in range(inc_ptr[i], inc_ptr[i + 1]):
            e = elem_of[t]
            for q in range(nn):
                j = nodes[e, q]
                if marker[j] != i:
                    marker[j] = i
                    counts[i + 1] += 1
    indptr = np.cumsum(counts)
    indices = np.empty(indptr[-1], dtype=np.int64)
    marker[:] = -1
    for i in range(n_rows):
        k = indptr[i]
        for t in range(inc_ptr[i], inc_ptr[i + 1]):
            e = elem_of[t]
            for q in range(nn):
                j = nodes[e, q]
                if marker[j] != i:
                    marker[j] = i
                    indices[k] = j
                    k += 1
        indices[indptr[i]:indptr[i + 1]].sort()
    return indptr, indices


@numba.njit(cache=True)
def _expand_blocks(block_indptr, block_indices, d, like):
    """DOF-level CSR (indptr, indices) of a block pattern with d x d blocks, rows block-row-major."""
    n_rows = block_indptr.shape[0] - 1
    indptr = np.zeros(n_rows * d + 1, dtype=type(like))
    indices = np.empty(block_indptr[-1] * d * d, dtype=type(like))
    for i in range(n_rows):
        start, stop = block_indptr[i], block_indptr[i + 1]
        width = stop - start
        for a in range(d):
            r = i * d + a
            base = start * d * d + a * width * d
            indptr[r + 1] = base + width * d
            for jj in range(width):
                col = block_indices[start + jj] * d
                for b in range(d):
                    indices[base + jj * d + b] = col + b
    return indptr, indices


@numba.njit(cache=True)
def _element_slots(nodes, indptr, indices):
    """Slot (position in the block CSR) of every element node pair, (m, nn*nn), by bisection."""
    m, nn = nodes.shape
    slot = np.empty((m, nn * nn), dtype=np.int64)
    for e in range(m):
        for p in range(nn):
            i = nodes[e, p]
            lo0 = indptr[i]
            hi0 = indptr[i + 1]
            for q in range(nn):
                j = nodes[e, q]
                lo, hi = lo0, hi0
                while lo < hi:
                    mid = (lo + hi) // 2
                    if indices[mid] < j:
                        lo = mid + 1
                    else:
                        hi = mid
                slot[e, p * nn + q] = lo
    return slot


@numba.njit(cache=True, parallel=True)
def _gather_rows(Ke, inc_ptr, inc, slot, block_indptr, d, data):
    """CSR data of the summed element matrices, one node's block row at a time (rows in parallel:
    each row is written only by its own node's elements, so there are no races).

    ``inc[inc_ptr[i]:inc_ptr[i+1]]`` lists ``e * nn + p`` for every element e whose local node p is
    node i; block slot s of row i holds entry (a, b) at
    block_indptr[i] d^2 + a (blocks in row i) d + (s - block_indptr[i]) d + b.
    """
    m, k, _ = Ke.shape
    nn = k // d
    n_rows = block_indptr.shape[0] - 1
    for i in numba.prange(n_rows):
        start = block_indptr[i]
        width = block_indptr[i + 1] - start
        for t in range(inc_ptr[i], inc_ptr[i + 1]):
            e = inc[t] // nn
            p = inc[t] - e * nn
            for q in range(nn):
                base = start * d * d + (slot[e, p * nn + q] - start) * d
                for a in range(d):
                    row = base + a * width * d
                    for b in range(d):
                        data[row + b] += Ke[e, p * d + a, q * d + b]


@numba.njit(cache=True, parallel=True)
def _gather_rows_combination(A, a, B, b, inc_ptr, inc, slot, block_indptr, d, data):
    """As :func:`_gather_rows` for the element matrices ``a[e] A[e] + b[e] B[e]``."""
    m, k, _ = A.shape
    nn = k // d
    n_rows = block_indptr.shape[0] - 1
    for i in numba.prange(n_rows):
        start = block_indptr[i]
        width = block_indptr[i + 1] - start
        for t in range(inc_ptr[i], inc_ptr[i + 1]):
            e = inc[t] // nn
            p = inc[t] - e * nn
            ae, be = a[e], b[e]
            for q in range(nn):
                base = start * d * d + (slot[e, p * nn + q] - start) * d
                for r in range(d):
                    row = base + r * width * d
                    for c in range(d):
                        data[row + c] += ae * A[e, p * d + r, q * d + c] + be * B[e, p * d + r, q * d + c]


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
