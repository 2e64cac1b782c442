"""Frame-aligned volume parametrization (paper 004 §4.3, eq. 6-11): stressform.param.volume."""

from __future__ import annotations

import numpy as np
import pytest
from test_truss_frames import bending_bar, fitted_bar

from stressform.errors import InputError
from stressform.fem.tet import tet_volumes
from stressform.fields.frames3d import rotation_matrices
from stressform.geometry.primitives import box_tet_mesh
from stressform.param.volume import (
    directional_gradient_operators,
    fit_parametrization,
    gradient_alignment_deg,
)


def jittered_box(size=(3.0, 2.0, 1.0), divisions=(6, 4, 2), seed=0):
    """Box tets with interior vertices moved randomly (so that the mesh is not axis-aligned)."""
    points, tets = box_tet_mesh(size, divisions)
    rng = np.random.default_rng(seed)
    interior = np.all((points > 1e-9) & (points < np.array(size) - 1e-9), axis=1)
    points[interior] += rng.uniform(-0.06, 0.06, (interior.sum(), 3))
    return points, tets


def test_directional_gradients_of_linear_functions_are_exact():
    """G_i f = r_i · a for the linear f = a · x on any tet mesh (P1 reproduces linears)."""
    points, tets = jittered_box()
    rng = np.random.default_rng(1)
    frames = rotation_matrices(rng.normal(size=(len(tets), 3)))
    a = np.array([0.3, -1.2, 2.0])
    for i, G in enumerate(directional_gradient_operators(points, tets, frames)):
        np.testing.assert_allclose(G @ (points @ a), frames[:, :, i] @ a, atol=1e-12)


@pytest.mark.parametrize("beta", [1.0, 0.1, 4.0])
def test_constant_identity_frames_give_the_coordinates(beta):
    """Frames = identity: eq. 11 has the exact minimiser φ = x, y, z (+ const), so the normalised
    φ̃ = s (x - min x) with one common s = ρ / (largest extent): to 1e-8, residual 0."""
    points, tets = jittered_box()
    frames = np.broadcast_to(np.eye(3), (len(tets), 3, 3))
    result = fit_parametrization(points, tets, frames, regularity=beta, resolution=6.0)
    expected = (points - points.min(axis=0)) * (6.0 / 3.0)
    assert np.abs(result.phi - expected).max() < 1e-8
    assert result.residual < 1e-16
    assert result.scale == pytest.approx(2.0, rel=1e-12)


def test_rotated_constant_frames_give_rotated_coordinates():
    """Constant frames R: φ_i = r_i · x exactly (the gradient of φ_i is r_i)."""
    points, tets = jittered_box()
    R = rotation_matrices(np.array([[0.4, -0.2, 0.9]]))[0]
    frames = np.broadcast_to(R, (len(tets), 3, 3))
    result = fit_parametrization(points, tets, frames, regularity=0.5, resolution=1.0)
    exact = points @ R                                                 # column i = r_i · x
    np.testing.assert_allclose(result.raw - result.raw[0], exact - exact[0], atol=1e-9)
    vol = tet_volumes(points, tets)
    assert gradient_alignment_deg(points, tets, result.phi, frames, vol) < 1e-6


def test_bending_bar_parametrization_follows_the_frames():
    """On the fitted bending-bar frame field (6480 tets), ∇φ_i vs r_i: volume-weighted mean angle
    below 15° (measured 8.4° at β = 1, 7.0° at β = 0.1); normalised range [0, ρ] on the longest."""
    points, tets, _stress, vol = bending_bar()
    frames = fitted_bar().frames
    for beta in (1.0, 0.1):
        result = fit_parametrization(points, tets, frames, regularity=beta, resolution=10.0)
        assert gradient_alignment_deg(points, tets, result.phi, frames, vol) < 15.0
        assert result.phi.min(axis=0) == pytest.approx(np.zeros(3), abs=1e-12)
        assert result.phi.max() == pytest.approx(10.0, rel=1e-12)
        assert 0.0 < result.residual < 0.5
        assert result.solver.relative_residual < 1e-8


def test_bad_input_raises_input_error():
    points, tets = jittered_box()
    frames = np.broadcast_to(np.eye(3), (len(tets), 3, 3))
    with pytest.raises(InputError, match="regularity"):
        fit_parametrization(points, tets, frames, regularity=0.0)
    with pytest.raises(InputError, match="orthonormal"):
        fit_parametrization(points, tets, 2.0 * frames)
    with pytest.raises(InputError, match="frames must have shape"):
        fit_parametrization(points, tets, frames[:-1])
