"""Super-element hexahedral analysis of an implicit shape on a regular grid (paper 000 section 5.2).

The design domain is covered by a coarse regular grid of trilinear 8-node hexahedra, the *super
elements* (paper 000 Fig. 7), which carry the displacement field. Each super element is split into
``n x n x n`` *background* sub-cubes that resolve the geometry: the implicit shape ``Phi`` is
sampled at the background nodes and smoothed by the regularized Heaviside ``H`` (eq. 18); the
density of sub-cube ``j`` is ``Hbar_j = 1/8 sum_l H(Phi_l)`` over its 8 corners (eq. 24-25). The
element stiffness is ``K_e = sum_j Hbar_ej K0_j`` (eq. 25) with the sub-stiffness matrices

    K0_j = int_{sub-cube j} B^T D B dV     (24, 24),  j = 0 .. n^3 - 1,

integrated exactly (2x2x2 Gauss points inside every sub-cube; the integrand is quadratic per axis),
so ``sum_j K0_j`` is the full-element stiffness (the paper's eq. 26 evaluates ``B`` once at each
sub-cube centre instead, which is not exact). ``K0`` depends only on the spacing, ``n`` and the
material, so it is computed once; an optimization iteration only re-evaluates ``Hbar`` and runs one
``(m, n^3) @ (n^3, 576)`` product plus a scatter into a fixed CSR pattern.

Incompatible modes (beyond the paper). A trilinear brick locks in bending: a shell one or two
super elements thick came out 3-5 times too stiff against P2 tetrahedra (tests/
test_engrave_acceptance.py). With ``incompatible=True`` each element also carries Wilson's nine
bubble modes ``(1 - xi_a^2) e_c`` (a, c = x, y, z; Wilson, Taylor, Doherty and Ghaboussi 1973),
which represent pure bending exactly. They are internal to the element and condensed out,

    K_e = K_uu - K_ua K_aa^-1 K_au,     with  [[K_uu, K_ua], [K_au, K_aa]] = sum_j Hbar_ej K0_j (33, 33),

so the global system keeps 3 DOFs per node. On the regular grid the Jacobian is constant, so the
bubble gradients integrate to zero over each element and the patch test holds without Taylor's
correction. The condensed energy is the minimum over the bubble amplitudes ``a`` of the full one,
so (envelope theorem) ``dC/dHbar_ej = -[u_e; a_e]^T K0_j [u_e; a_e]`` with ``a_e = -K_aa^-1 K_au u_e``.

Conventions
-----------
- Grid: ``origin`` (3,), cell edge lengths ``spacing`` (3,), ``shape = (nx, ny, nz)`` cells, a cell
  mask ``active`` (nx, ny, nz). Lattice nodes ``(i, j, k)``, ``0 <= i <= nx``, have the flat C-order
  index ``(i * (ny + 1) + j) * (nz + 1) + k``; only nodes of active cells are numbered (``0 ..
  n_nodes - 1``, in lattice order).
- Hex local node order (VTK ``hexahedron``): ``(0,0,0) (1,0,0) (1,1,0) (0,1,0) (0,0,1) (1,0,1)
  (1,1,1) (0,1,1)``; DOFs 3 per node, node-major ``[ux, uy, uz]`` (``node_dofs(elements, 3)``).
- Sub-cube ``j = (a * n + b) * n + c`` has offsets ``(a, b, c)`` along ``(x, y, z)``.
- Voigt order ``[xx, yy, zz, yz, xz, xy]`` with engineering shear (``stressform.fem.tet``).
- Consistent units: lengths in m, Young's modulus in Pa give stiffness in N/m, loads in N.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numba
import numpy as np
import scipy.sparse as sp

from stressform.errors import InputError
from stressform.fem.assembly import AssemblyPattern, node_dofs
from stressform.fem.tet import elasticity_matrix

#: Floor of the regularized Heaviside (eq. 18): the ersatz stiffness of void, which keeps the global
#: stiffness matrix non-singular. Paper 000 sets alpha = 0.001.
HEAVISIDE_FLOOR = 1e-3

#: Width of the Heaviside transition as a fraction of the largest size of the shell model: paper 000
#: section 5.1 sets eta to one fiftieth of the maximum size.
HEAVISIDE_WIDTH_FRACTION = 1.0 / 50.0

#: Background sub-cubes per super-element edge supported by ``hex_substiffness`` (paper 000 Fig. 8
#: compares 1:8, 1:27 and 1:64 and uses 1:27 by default).
SUBDIVISIONS = (1, 2, 3, 4)
DEFAULT_SUBDIVISIONS = 3

#: Corner offsets of the hex local nodes (VTK order), (8, 3).
HEX_CORNERS = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],
                        [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], dtype=np.int64)

#: Gauss-Legendre 2-point abscissae on [0, 1]; with weights 1/2 they integrate cubics exactly.
_GAUSS_01 = np.array([0.5 - 0.5 / np.sqrt(3.0), 0.5 + 0.5 / np.sqrt(3.0)])

#: Trilinear weights of a point are accepted up to this distance outside its cell, in cell edges
#: (load points on the surface of the active region lie up to half a cell out of the nearest cell).
LOAD_POINT_MAX_CELLS = 1.0

#: Element DOFs of a brick: 8 nodes x 3, and with the 9 incompatible (bubble) modes.
NODE_DOFS = 24
INCOMPATIBLE_DOFS = 33

#: Elements per block of the batched condensation of incompatible modes (``SuperElementStiffness``):
#: bounds its (block, 33, 33) temporaries to ~70 MB.
CONDENSATION_CHUNK = 8192

#: Elements per block of ``compliance_sensitivity_subcells``: one BLAS product (block, 24) @ (24, 24 n^3)
#: of ~40 MB at n = 3 instead of a (m, 24 n^3) temporary (0.76 s against 1.4 s for a compiled
#: element loop at 108k elements, n = 3).
SENSITIVITY_CHUNK = 8192

_COMPONENTS = {"x": 0, "y": 1, "z": 2}


# --------------------------------------------------------------------------------------------
# regularized Heaviside, eq. 18


def heaviside(phi, eta: float, alpha: float = HEAVISIDE_FLOOR) -> np.ndarray:
    """Regularized Heaviside of paper 000 eq. 18.

    ``H = 1`` for ``phi > eta``, ``alpha`` for ``phi < -eta``, and the cubic
    ``3 (1 - alpha) / 4 (phi / eta - phi^3 / (3 eta^3)) + (1 + alpha) / 2`` between (C1 at +-eta).

    Parameters
    ----------
    phi : array of float64
        Implicit values (length; positive inside the part, eq. 13).
    eta : float
        Half width of the transition (length), > 0.
    alpha : float
        Void floor in [0, 1).
    """
    eta, alpha = _heaviside_parameters(eta, alpha)
    t = np.asarray(phi, dtype=np.float64) / eta
    cubic = 0.75 * (1.0 - alpha) * (t - t ** 3 / 3.0) + 0.5 * (1.0 + alpha)
    return np.where(t >= 1.0, 1.0, np.where(t <= -1.0, alpha, cubic))


def heaviside_derivative(phi, eta: float, alpha: float = HEAVISIDE_FLOOR) -> np.ndarray:
    """``dH / dphi`` (1/length) of :func:`heaviside`: ``3 (1 - alpha) / (4 eta) (1 - (phi/eta)^2)``
    inside ``|phi| <= eta``, 0 outside."""
    eta, alpha = _heaviside_parameters(eta, alpha)
    t = np.asarray(phi, dtype=np.float64) / eta
    return np.where(np.abs(t) <= 1.0, 0.75 * (1.0 - alpha) / eta * (1.0 - t * t), 0.0)


def default_heaviside_width(extent) -> float:
    """``eta`` of paper 000: ``HEAVISIDE_WIDTH_FRACTION`` times the largest of ``extent`` (3,), the
    bounding-box size of the shell model (length)."""
    extent = np.asarray(extent, dtype=np.float64)
    size = float(np.max(extent)) if extent.size else 0.0
    if not size > 0.0:
        raise InputError(f"the model's bounding box {extent.tolist()} has no extent: cannot set eta")
    return HEAVISIDE_WIDTH_FRACTION * size


def _heaviside_parameters(eta, alpha) -> tuple[float, float]:
    eta, alpha = float(eta), float(alpha)
    if not eta > 0.0:
        raise InputError(f"Heaviside width eta must be > 0, got {eta}")
    if not 0.0 <= alpha < 1.0:
        raise InputError(f"Heaviside floor alpha must lie in [0, 1), got {alpha}")
    return eta, alpha


# --------------------------------------------------------------------------------------------
# the grid


@dataclass(frozen=True, eq=False)
class HexGrid:
    """A regular hexahedral grid of which only the ``active`` cells carry elements.

    Attributes
    ----------
    origin : (3,) float64
        Position of lattice node (0, 0, 0) (length).
    spacing : (3,) float64
        Cell edge lengths (length).
    shape : (3,) int64
        Cells per axis ``(nx, ny, nz)``.
    active : (nx, ny, nz) bool
        Cells that carry an element (those meeting the shell).
    cells : (m, 3) int64
        Lattice index ``(i, j, k)`` of each active cell, C order; element ``e`` is cell ``cells[e]``.
    elements : (m, 8) int64
        Active node numbers of each element's corners (``HEX_CORNERS`` order).
    node_lattice : (n_nodes,) int64
        Flat lattice index of each active node (increasing).
    node_index : (prod(shape + 1),) int64
        Active node number of each lattice node, -1 where no active cell touches it.
    points : (n_nodes, 3) float64
        Coordinates of the active nodes (length).
    """

    origin: np.ndarray
    spacing: np.ndarray
    shape: np.ndarray
    active: np.ndarray
    cells: np.ndarray = field(repr=False)
    elements: np.ndarray = field(repr=False)
    node_lattice: np.ndarray = field(repr=False)
    node_index: np.ndarray = field(repr=False)
    points: np.ndarray = field(repr=False)

    @property
    def node_shape(self) -> tuple[int, int, int]:
        """Lattice nodes per axis ``(nx + 1, ny + 1, nz + 1)``."""
        return tuple(int(s) + 1 for s in self.shape)

    @property
    def n_nodes(self) -> int:
        return int(self.node_lattice.size)

    @property
    def n_elements(self) -> int:
        return int(self.cells.shape[0])

    @property
    def ndof(self) -> int:
        return 3 * self.n_nodes

    @property
    def element_dofs(self) -> np.ndarray:
        """DOF map (m, 24) int64, node-major."""
        return node_dofs(self.elements, 3)

    @property
    def cell_volume(self) -> float:
        return float(np.prod(self.spacing))


def hex_grid(origin, spacing, shape, active=None) -> HexGrid:
    """A :class:`HexGrid` of ``shape`` cells of size ``spacing`` from ``origin``.

    Parameters
    ----------
    origin : (3,) float
        Lower corner (length).
    spacing : float or (3,) float
        Cell edge length(s) (length), > 0.
    shape : (3,) int
        Cells per axis, each >= 1.
    active : (nx, ny, nz) bool or None
        Cells that carry elements; None activates all.

    Raises
    ------
    InputError
        For a non-positive spacing or shape, a mask of the wrong shape, or no active cell.
    """
    origin = np.asarray(origin, dtype=np.float64).reshape(3)
    spacing = np.broadcast_to(np.asarray(spacing, dtype=np.float64), (3,)).copy()
    shape = np.asarray(shape, dtype=np.int64).reshape(3)
    if not np.all(spacing > 0.0) or not np.all(np.isfinite(spacing)):
        raise InputError(f"grid spacing must be positive and finite, got {spacing.tolist()}")
    if np.any(shape < 1):
        raise InputError(f"grid shape must have at least one cell per axis, got {shape.tolist()}")
    if active is None:
        active = np.ones(tuple(shape), dtype=bool)
    active = np.asarray(active, dtype=bool)
    if active.shape != tuple(shape):
        raise InputError(f"active cell mask has shape {active.shape}, the grid {tuple(shape.tolist())}")
    cells = np.argwhere(active).astype(np.int64)
    if cells.shape[0] == 0:
        raise InputError("no active cell: the shape does not meet the grid; enlarge or move the grid")
    node_shape = shape + 1
    strides = np.array([node_shape[1] * node_shape[2], node_shape[2], 1], dtype=np.int64)
    corner_lattice = (cells[:, None, :] + HEX_CORNERS[None, :, :]) @ strides     # (m, 8)
    n_lattice = int(np.prod(node_shape))
    used = np.zeros(n_lattice, dtype=bool)
    used[corner_lattice.ravel()] = True
    node_lattice = np.flatnonzero(used)
    node_index = np.full(n_lattice, -1, dtype=np.int64)
    node_index[node_lattice] = np.arange(node_lattice.size)
    elements = node_index[corner_lattice]
    ijk = np.stack(np.unravel_index(node_lattice, tuple(node_shape)), axis=1)
    points = origin + ijk * spacing
    for a in (origin, spacing, shape, active, cells, elements, node_lattice, node_index, points):
        a.setflags(write=False)
    return HexGrid(origin, spacing, shape, active, cells, elements, node_lattice, node_index, points)


# --------------------------------------------------------------------------------------------
# element matrices


def hex_element_stiffness(spacing, youngs_modulus: float, poisson_ratio: float) -> np.ndarray:
    """Stiffness (24, 24) of one trilinear 8-node brick with edges ``spacing``, 2x2x2 Gauss.

    Parameters
    ----------
    spacing : float or (3,) float
        Edge lengths (length).
    youngs_modulus : float
        Pa.
    poisson_ratio : float
        In (-1, 0.5).

    Returns
    -------
    (24, 24) float64
        Symmetric positive semi-definite with the 6 rigid-body modes as null space (N/length).
    """
    return hex_substiffness(spacing, 1, youngs_modulus, poisson_ratio)[0]


def hex_substiffness(spacing, n: int, youngs_modulus: float, poisson_ratio: float,
                     incompatible: bool = False) -> np.ndarray:
    """Sub-stiffness matrices ``K0_j`` (n^3, 24, 24) of a brick over its n^3 sub-cubes (eq. 25-26).

    ``K0_j = int_{sub-cube j} B^T D B dV`` by 2x2x2 Gauss points in each sub-cube (exact), so
    ``sum_j K0_j = hex_element_stiffness(spacing, ...)``. Sub-cube order ``j = (a n + b) n + c``.
    With ``incompatible`` the matrices are (n^3, 33, 33): the 24 nodal DOFs, then the 9 bubble
    amplitudes, mode-major ``[(1-xi^2) x, y, z, (1-eta^2) x, y, z, (1-zeta^2) x, y, z]`` (module
    docstring; still exact, the integrand stays quadratic per axis).
    Cached per ``(spacing, n, poisson_ratio, incompatible)``; the result is a fresh array.

    Raises
    ------
    InputError
        For ``n`` not in ``SUBDIVISIONS``, non-positive spacing or modulus, or an invalid Poisson ratio.
    """
    spacing = np.broadcast_to(np.asarray(spacing, dtype=np.float64), (3,))
    if not np.all(spacing > 0.0):
        raise InputError(f"element spacing must be positive, got {spacing.tolist()}")
    if int(n) != n or int(n) not in SUBDIVISIONS:
        raise InputError(f"sub-cubes per edge n must be one of {SUBDIVISIONS}, got {n}")
    if not float(youngs_modulus) > 0.0:
        raise InputError(f"youngs_modulus must be > 0, got {youngs_modulus}")
    unit = _unit_substiffness(tuple(float(s) for s in spacing), int(n), float(poisson_ratio), bool(incompatible))
    return float(youngs_modulus) * unit


@functools.lru_cache(maxsize=32)
def _unit_substiffness(spacing: tuple, n: int, poisson_ratio: float, incompatible: bool = False) -> np.ndarray:
    """``hex_substiffness`` for a unit Young's modulus (read-only cached array)."""
    D = elasticity_matrix(1.0, poisson_ratio)
    h = np.asarray(spacing)
    # Gauss points of every sub-cube in reference coordinates [0, 1]^3: (n^3, 8, 3)
    sub = np.stack(np.meshgrid(*(np.arange(n),) * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    gp = np.stack(np.meshgrid(*(_GAUSS_01,) * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    xi = (sub[:, None, :] + gp[None, :, :]) / n
    dN = _trilinear_gradients(xi.reshape(-1, 3)) / h                  # (p, 8, 3) per length
    if incompatible:
        dN = np.concatenate([dN, _bubble_gradients(xi.reshape(-1, 3)) / h], axis=1)   # (p, 11, 3)
    B = _strain_matrices(dN)                                          # (p, 6, 24 or 33)
    k = B.shape[2]
    weight = np.prod(h) / (8.0 * n ** 3)                              # Gauss weight x Jacobian
    K = np.einsum("pji,jk,pkl->pil", B, D, B, optimize=True) * weight
    K = K.reshape(n ** 3, 8, k, k).sum(axis=1)
    K = 0.5 * (K + K.transpose(0, 2, 1))
    K.setflags(write=False)
    return K


def _trilinear_values(xi: np.ndarray) -> np.ndarray:
    """Trilinear shape functions (p, 8) at reference points ``xi`` (p, 3) in [0, 1]^3."""
    c = HEX_CORNERS[None, :, :]
    f = np.where(c == 1, xi[:, None, :], 1.0 - xi[:, None, :])
    return f.prod(axis=2)


def _trilinear_gradients(xi: np.ndarray) -> np.ndarray:
    """Reference gradients (p, 8, 3) of the trilinear shape functions at ``xi`` (p, 3)."""
    c = HEX_CORNERS[None, :, :]
    f = np.where(c == 1, xi[:, None, :], 1.0 - xi[:, None, :])       # (p, 8, 3) factors
    df = np.where(c == 1, 1.0, -1.0) * np.ones_like(f)
    out = np.empty_like(f)
    out[..., 0] = df[..., 0] * f[..., 1] * f[..., 2]
    out[..., 1] = f[..., 0] * df[..., 1] * f[..., 2]
    out[..., 2] = f[..., 0] * f[..., 1] * df[..., 2]
    return out


def _bubble_gradients(xi: np.ndarray) -> np.ndarray:
    """Reference gradients (p, 3, 3) of Wilson's bubbles ``b_a = 4 s_a (1 - s_a)`` (``1 - xi_a^2`` on
    [-1, 1]) at ``xi`` (p, 3) in [0, 1]^3: ``db_a/ds_c = 4 (1 - 2 s_a)`` for c = a, else 0."""
    out = np.zeros((xi.shape[0], 3, 3))
    idx = np.arange(3)
    out[:, idx, idx] = 4.0 * (1.0 - 2.0 * xi)
    return out


def _strain_matrices(dN: np.ndarray) -> np.ndarray:
    """Strain-displacement matrices B (p, 6, 3 k) from shape gradients dN (p, k, 3), Voigt
    ``[xx, yy, zz, yz, xz, xy]``, engineering shear, DOFs function-major ``[ux, uy, uz]``."""
    p, k = dN.shape[:2]
    B = np.zeros((p, 6, k, 3))
    gx, gy, gz = dN[..., 0], dN[..., 1], dN[..., 2]
    B[:, 0, :, 0] = gx
    B[:, 1, :, 1] = gy
    B[:, 2, :, 2] = gz
    B[:, 3, :, 1], B[:, 3, :, 2] = gz, gy
    B[:, 4, :, 0], B[:, 4, :, 2] = gz, gx
    B[:, 5, :, 0], B[:, 5, :, 1] = gy, gx
    return B.reshape(p, 6, 3 * k)


# --------------------------------------------------------------------------------------------
# background nodes and sub-cube densities, eq. 24-25


@dataclass(frozen=True, eq=False)
class BackgroundNodes:
    """The background (fine) lattice nodes of the active cells, where ``Phi`` is sampled.

    Attributes
    ----------
    n : int
        Sub-cubes per super-element edge.
    points : (q, 3) float64
        Unique background nodes of the active cells (length), in fine-lattice order.
    cell_nodes : (m, (n+1)^3) int64
        Index into ``points`` of the ``(n+1)^3`` background nodes of each element, local order
        ``(a * (n+1) + b) * (n+1) + c``.
    lattice : (q,) int64
        Flat index of each point in the fine lattice ``(n nx + 1, n ny + 1, n nz + 1)``.
    """

    n: int
    points: np.ndarray = field(repr=False)
    cell_nodes: np.ndarray = field(repr=False)
    lattice: np.ndarray = field(repr=False)

    @property
    def n_points(self) -> int:
        return int(self.points.shape[0])


def background_nodes(grid: HexGrid, n: int = DEFAULT_SUBDIVISIONS) -> BackgroundNodes:
    """The background nodes of ``grid``'s active cells with ``n`` sub-cubes per edge (Fig. 7)."""
    if int(n) != n or int(n) < 1:
        raise InputError(f"sub-cubes per edge n must be a positive integer, got {n}")
    n = int(n)
    fine_shape = grid.shape * n + 1
    strides = np.array([fine_shape[1] * fine_shape[2], fine_shape[2], 1], dtype=np.int64)
    local = np.stack(np.meshgrid(*(np.arange(n + 1),) * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    base = (grid.cells * n) @ strides                                 # (m,)
    lattice_of_cell = base[:, None] + local @ strides                 # (m, (n+1)^3)
    used = np.zeros(int(np.prod(fine_shape)), dtype=bool)
    used[lattice_of_cell.ravel()] = True
    lattice = np.flatnonzero(used)
    cell_nodes = np.searchsorted(lattice, lattice_of_cell)
    ijk = np.stack(np.unravel_index(lattice, tuple(fine_shape)), axis=1)
    points = grid.origin + ijk * (grid.spacing / n)
    for a in (points, cell_nodes, lattice):
        a.setflags(write=False)
    return BackgroundNodes(n, points, cell_nodes, lattice)


def _subcube_corners(n: int) -> np.ndarray:
    """Local background-node index (n^3, 8) of the corners of each sub-cube (``HEX_CORNERS``)."""
    sub = np.stack(np.meshgrid(*(np.arange(n),) * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    c = sub[:, None, :] + HEX_CORNERS[None, :, :]
    return (c[..., 0] * (n + 1) + c[..., 1]) * (n + 1) + c[..., 2]


@numba.njit(cache=True, parallel=True)
def _corner_average(values, cell_nodes, corners, out):
    m = cell_nodes.shape[0]
    s, c = corners.shape
    for e in numba.prange(m):
        for j in range(s):
            acc = 0.0
            for q in range(c):
                acc += values[cell_nodes[e, corners[j, q]]]
            out[e, j] = acc / c


def subcube_density(node_heaviside: np.ndarray, background: BackgroundNodes) -> np.ndarray:
    """Sub-cube densities ``Hbar`` (m, n^3): the mean of ``H`` over each sub-cube's 8 corners
    (paper 000 eq. 24-25). ``node_heaviside`` (q,) float64 is ``H(Phi)`` at ``background.points``."""
    values = _background_values(node_heaviside, background, "node_heaviside")
    n = background.n
    out = np.empty((background.cell_nodes.shape[0], n ** 3))
    _corner_average(values, background.cell_nodes, _subcube_corners(n), out)
    return out


def subcube_density_adjoint(d_hbar: np.ndarray, background: BackgroundNodes) -> np.ndarray:
    """Chain rule through :func:`subcube_density`: given ``dF/dHbar`` (m, n^3) of any function F,
    return ``dF/dH`` (q,) at the background nodes (each sub-cube passes 1/8 to each corner).

    Multiply by ``heaviside_derivative(Phi)`` for ``dF/dPhi`` at the nodes; the pattern parameters
    chain in from there (eq. 27-28)."""
    n = background.n
    d_hbar = np.asarray(d_hbar, dtype=np.float64)
    m = background.cell_nodes.shape[0]
    if d_hbar.shape != (m, n ** 3):
        raise InputError(f"d_hbar must have shape {(m, n ** 3)}, got {d_hbar.shape}")
    out = np.zeros(background.n_points)
    _corner_scatter(np.ascontiguousarray(d_hbar), background.cell_nodes, _subcube_corners(n), out)
    return out


@numba.njit(cache=True)
def _corner_scatter(d_hbar, cell_nodes, corners, out):
    # serial: neighbouring elements share background nodes
    m = cell_nodes.shape[0]
    s, c = corners.shape
    for e in range(m):
        for j in range(s):
            share = d_hbar[e, j] / c
            for q in range(c):
                out[cell_nodes[e, corners[j, q]]] += share


def element_volumes(hbar: np.ndarray, spacing) -> np.ndarray:
    """Material volume (m,) of each super element, ``sum_j Hbar_j v_b`` (eq. 24), ``v_b`` the
    background-cube volume (length^3); ``hbar`` (m, n^3). Its derivative by ``Hbar_j`` is ``v_b``."""
    hbar = np.asarray(hbar, dtype=np.float64)
    n3 = hbar.shape[1]
    n = round(n3 ** (1.0 / 3.0))
    if n ** 3 != n3:
        raise InputError(f"hbar must have n^3 columns, got {n3}")
    spacing = np.broadcast_to(np.asarray(spacing, dtype=np.float64), (3,))
    return hbar.sum(axis=1) * (float(np.prod(spacing)) / n3)


def _background_values(values, background: BackgroundNodes, name: str) -> np.ndarray:
    values = np.ascontiguousarray(values, dtype=np.float64)
    if values.shape != (background.n_points,):
        raise InputError(f"{name} must have one value per background node ({background.n_points},), "
                         f"got shape {values.shape}")
    return values


# --------------------------------------------------------------------------------------------
# assembly and sensitivities


class SuperElementStiffness:
    """Global stiffness of super elements on a :class:`HexGrid`, pattern built once (eq. 25).

    Parameters
    ----------
    grid : HexGrid
    n : int
        Background sub-cubes per super-element edge (``SUBDIVISIONS``).
    youngs_modulus : float
        Solid Young's modulus (Pa), ``epsilon_0`` of eq. 26.
    poisson_ratio : float
    incompatible : bool
        Add Wilson's nine incompatible bubble modes per element, condensed out (module docstring);
        False gives the paper's trilinear brick.

    ``matrix(hbar)`` returns the CSR matrix (3 n_nodes, 3 n_nodes) for sub-cube densities ``hbar``
    (m, n^3); every call re-uses the sparsity pattern and only recomputes values.
    ``free_matrix(hbar, free)`` is its restriction to the free DOFs, by a gather into a
    pattern computed on the first call for that ``free``. ``compliance_sensitivity(hbar, u_e)`` is
    eq. 27 for either element.
    """

    def __init__(self, grid: HexGrid, n: int, youngs_modulus: float, poisson_ratio: float,
                 incompatible: bool = False) -> None:
        self.grid = grid
        self.n = int(n)
        self.incompatible = bool(incompatible)
        self.substiffness = hex_substiffness(grid.spacing, self.n, youngs_modulus, poisson_ratio,
                                             incompatible=self.incompatible)
        k = self.substiffness.shape[1]
        self._flat = np.ascontiguousarray(self.substiffness.reshape(self.n ** 3, k * k))
        self.pattern = AssemblyPattern(grid.element_dofs, grid.ndof)
        self._free_key: np.ndarray | None = None
        self._free_pattern: tuple | None = None
        self._recovery_for: np.ndarray | None = None
        self._recovery: np.ndarray | None = None      # (m, 9, 24): bubble amplitudes = R @ u_e

    def _check(self, hbar) -> np.ndarray:
        hbar = np.asarray(hbar, dtype=np.float64)
        shape = (self.grid.n_elements, self.n ** 3)
        if hbar.shape != shape:
            raise InputError(f"hbar must have shape {shape} (elements, sub-cubes), got {hbar.shape}")
        return hbar

    def element_matrices(self, hbar: np.ndarray) -> np.ndarray:
        """``K_e`` (m, 24, 24) for ``hbar`` (m, n^3): ``sum_j Hbar_ej K0_j`` (one matrix product),
        with the bubble modes condensed out when ``incompatible`` (and their recovery operator
        ``-K_aa^-1 K_au`` kept for ``element_modes``)."""
        hbar = self._check(hbar)
        if not self.incompatible:
            return (hbar @ self._flat).reshape(-1, NODE_DOFS, NODE_DOFS)
        m = hbar.shape[0]
        out = np.empty((m, NODE_DOFS, NODE_DOFS))
        recovery = np.empty((m, INCOMPATIBLE_DOFS - NODE_DOFS, NODE_DOFS))
        for start in range(0, m, CONDENSATION_CHUNK):
            block = slice(start, start + CONDENSATION_CHUNK)
            full = (hbar[block] @ self._flat).reshape(-1, INCOMPATIBLE_DOFS, INCOMPATIBLE_DOFS)
            r = -np.linalg.solve(full[:, NODE_DOFS:, NODE_DOFS:], full[:, NODE_DOFS:, :NODE_DOFS])
            recovery[block] = r
            ke = full[:, :NODE_DOFS, :NODE_DOFS] + full[:, :NODE_DOFS, NODE_DOFS:] @ r
            out[block] = 0.5 * (ke + ke.transpose(0, 2, 1))
        self._recovery_for, self._recovery = hbar, recovery
        return out

    def element_modes(self, hbar: np.ndarray, u_e: np.ndarray) -> np.ndarray:
        """Element DOF vectors: ``u_e`` (m, 24) itself or, with ``incompatible``, (m, 33) with the
        condensed bubble amplitudes ``a_e = -K_aa^-1 K_au u_e`` at densities ``hbar`` appended."""
        u_e = np.asarray(u_e, dtype=np.float64)
        if not self.incompatible:
            return u_e
        if self._recovery_for is not hbar:
            self.element_matrices(hbar)
        return np.concatenate([u_e, np.einsum("eab,eb->ea", self._recovery, u_e)], axis=1)

    def compliance_sensitivity(self, hbar: np.ndarray, u_e: np.ndarray, dH: np.ndarray | None = None
                               ) -> np.ndarray:
        """``dC/dHbar_ej`` (m, n^3) of ``C = F^T U`` (eq. 27) at densities ``hbar`` and element
        displacements ``u_e`` (m, 24); the bubble modes enter through ``element_modes``."""
        return compliance_sensitivity_subcells(self.element_modes(hbar, u_e), self.substiffness, dH)

    def matrix(self, hbar: np.ndarray) -> sp.csr_matrix:
        """Global stiffness CSR (ndof, ndof) for sub-cube densities ``hbar`` (m, n^3)."""
        return self.pattern.matrix(self.element_matrices(hbar))

    def free_matrix(self, hbar: np.ndarray, free_dofs: np.ndarray) -> sp.csr_matrix:
        """``matrix(hbar)[free_dofs][:, free_dofs]`` (CSR, sorted indices) for sorted ``free_dofs``."""
        K = self.matrix(hbar)
        free_dofs = np.asarray(free_dofs, dtype=np.int64)
        if self._free_key is None or not np.array_equal(self._free_key, free_dofs):
            # positions of the kept entries in K.data, found once by slicing a matrix of positions
            positions = sp.csr_matrix((np.arange(1, K.nnz + 1, dtype=np.float64), K.indices, K.indptr),
                                      shape=K.shape)[free_dofs][:, free_dofs]
            positions.sort_indices()
            self._free_pattern = (positions.data.astype(np.int64) - 1, positions.indices, positions.indptr)
            self._free_key = free_dofs.copy()
        take, indices, indptr = self._free_pattern
        n = free_dofs.size
        return sp.csr_matrix((K.data[take], indices, indptr), shape=(n, n))


def compliance_sensitivity_subcells(u_e: np.ndarray, K0: np.ndarray, dH: np.ndarray | None = None) -> np.ndarray:
    """``dC/dHbar_ej = -u_e^T K0_j u_e`` (m, n^3) of the compliance ``C = F^T U`` (eq. 27).

    Parameters
    ----------
    u_e : (m, k) float64
        Element displacements (``u[grid.element_dofs]``, k = 24), loads independent of the design;
        with incompatible modes the extended vectors of ``SuperElementStiffness.element_modes``
        (k = 33).
    K0 : (n^3, k, k) float64
        Sub-stiffness matrices (:func:`hex_substiffness`).
    dH : (m, n^3) float64 or None
        Optional factor ``dHbar/dtheta`` per sub-cube; the result is then multiplied by it
        (one chain-rule step).

    Returns
    -------
    (m, n^3) float64 (J per unit density).
    """
    u_e = np.asarray(u_e, dtype=np.float64)
    K0 = np.asarray(K0, dtype=np.float64)
    k = u_e.shape[1] if u_e.ndim == 2 else -1
    if k not in (NODE_DOFS, INCOMPATIBLE_DOFS) or K0.ndim != 3 or K0.shape[1:] != (k, k):
        raise InputError(f"u_e must be (m, k) and K0 (s, k, k) with k = 24 or 33, got {u_e.shape} and {K0.shape}")
    s = K0.shape[0]
    flat = np.ascontiguousarray(K0.transpose(1, 0, 2).reshape(k, s * k))   # [a, j*k + b]
    out = np.empty((u_e.shape[0], s))
    for start in range(0, u_e.shape[0], SENSITIVITY_CHUNK):
        u = u_e[start:start + SENSITIVITY_CHUNK]
        Ku = (u @ flat).reshape(-1, s, k)                    # (c, s, k): (K0_j u_e) per sub-cube
        out[start:start + SENSITIVITY_CHUNK] = -np.einsum("csb,cb->cs", Ku, u)
    if dH is not None:
        out *= np.asarray(dH, dtype=np.float64)
    return out


# --------------------------------------------------------------------------------------------
# loads and supports on the grid


def trilinear_weights(grid: HexGrid, points, max_distance: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Active nodes (k, 8) and trilinear shape-function weights (k, 8) of ``points`` (k, 3).

    A point is located in the active cell that contains it, or, outside the active region, in the
    nearest active cell (its local coordinates clamped to the cell), so loads keep their total.

    Parameters
    ----------
    max_distance : float or None
        Largest accepted distance of a point from its cell (length); default
        ``LOAD_POINT_MAX_CELLS`` times the largest cell edge.

    Raises
    ------
    InputError
        If a point is farther than ``max_distance`` from every active cell.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if max_distance is None:
        max_distance = LOAD_POINT_MAX_CELLS * float(np.max(grid.spacing))
    rel = (points - grid.origin) / grid.spacing                       # in cell units
    ijk = np.clip(np.floor(rel).astype(np.int64), 0, grid.shape - 1)
    inside = np.all((rel >= 0) & (rel <= grid.shape), axis=1)
    flat_cell = np.ravel_multi_index(tuple(ijk.T), tuple(grid.shape))
    cell_number = np.full(int(np.prod(grid.shape)), -1, dtype=np.int64)
    cell_number[np.ravel_multi_index(tuple(grid.cells.T), tuple(grid.shape))] = np.arange(grid.n_elements)
    element = np.where(inside, cell_number[flat_cell], -1)
    missing = np.flatnonzero(element < 0)
    if missing.size:
        from scipy.spatial import cKDTree

        centres = grid.origin + (grid.cells + 0.5) * grid.spacing
        _, nearest = cKDTree(centres).query(points[missing])
        element[missing] = nearest
    local = rel - grid.cells[element]
    clamped = np.clip(local, 0.0, 1.0)
    distance = np.linalg.norm((local - clamped) * grid.spacing, axis=1)
    if np.any(distance > max_distance):
        worst = int(np.argmax(distance))
        raise InputError(f"point {points[worst].tolist()} is {distance[worst]:.3g} from the nearest active "
                         f"grid cell (limit {max_distance:.3g}): enlarge the grid or move the point")
    return grid.elements[element], _trilinear_values(clamped)


def point_loads(grid: HexGrid, points, forces, max_distance: float | None = None) -> np.ndarray:
    """Nodal load vector (3 n_nodes,) of point forces ``forces`` (k, 3) (N) at ``points`` (k, 3),
    spread by the trilinear shape functions (the consistent load of a point force)."""
    forces = np.asarray(forces, dtype=np.float64).reshape(-1, 3)
    nodes, w = trilinear_weights(grid, points, max_distance)
    if nodes.shape[0] != forces.shape[0]:
        raise InputError(f"{nodes.shape[0]} load points but {forces.shape[0]} forces")
    dofs = nodes[:, :, None] * 3 + np.arange(3)
    values = w[:, :, None] * forces[:, None, :]
    return np.bincount(dofs.ravel(), weights=values.ravel(), minlength=grid.ndof)


#: Barycentric points and weights of the degree-2 triangle rule used to spread face loads.
_TRIANGLE_POINTS = np.array([[2 / 3, 1 / 6, 1 / 6], [1 / 6, 2 / 3, 1 / 6], [1 / 6, 1 / 6, 2 / 3]])
_TRIANGLE_WEIGHTS = np.full(3, 1.0 / 3.0)


def face_loads(grid: HexGrid, vertices, faces, face_forces, max_distance: float | None = None) -> np.ndarray:
    """Nodal load vector (3 n_nodes,) of a total force per triangle ``face_forces`` (f, 3) (N) on
    the triangles ``faces`` (f, 3) of ``vertices`` (v, 3): each face's force is split over the
    3 points of the degree-2 triangle rule and spread by the trilinear shape functions."""
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    face_forces = np.asarray(face_forces, dtype=np.float64).reshape(-1, 3)
    if face_forces.shape[0] != faces.shape[0]:
        raise InputError(f"{faces.shape[0]} faces but {face_forces.shape[0]} face forces")
    qp = np.einsum("qk,fkd->fqd", _TRIANGLE_POINTS, vertices[faces]).reshape(-1, 3)
    qf = (face_forces[:, None, :] * _TRIANGLE_WEIGHTS[None, :, None]).reshape(-1, 3)
    return point_loads(grid, qp, qf, max_distance)


def support_nodes(grid: HexGrid, points, max_distance: float | None = None) -> np.ndarray:
    """Active nodes (sorted, unique) of the cells that hold ``points`` (k, 3): every node with a
    non-zero trilinear weight at one of the points, so a supported shell point is held by its cell."""
    nodes, w = trilinear_weights(grid, points, max_distance)
    return np.unique(nodes[w > 0.0])


def constrained_dofs(nodes, components) -> np.ndarray:
    """Sorted DOFs (int64) of ``components`` (any of "x" "y" "z" or 0 1 2) at ``nodes``."""
    comps = []
    for c in components:
        if isinstance(c, str):
            if c not in _COMPONENTS:
                raise InputError(f"unknown displacement component {c!r}: use x, y or z")
            comps.append(_COMPONENTS[c])
        elif int(c) in (0, 1, 2):
            comps.append(int(c))
        else:
            raise InputError(f"displacement component must be 0, 1 or 2, got {c}")
    nodes = np.asarray(nodes, dtype=np.int64).ravel()
    return np.unique((nodes[:, None] * 3 + np.asarray(sorted(set(comps)), dtype=np.int64)).ravel())
