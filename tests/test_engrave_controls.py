"""Custom patterns from drawings and the user's controls of ``engrave`` (issue 25 items 3-4, paper
000 §4.1.2-4.1.3, §4.2.1): the thin-plate-spline fit of several contours (eq. 8), pattern_file in
a run, ``--preview`` / ``max_iterations = 0``, a user orientation (global and per face), user
pattern centres, the B-spline order xi of the irregular patterns (eq. 7) and mirror symmetry.

References: contours from the analytic shapes they were drawn from; angles from the analytic
projection of the user's direction on a flat plate (frames R^z = I, eq. 9-10); the mirror image
of the layout and of the design from the reflection formula.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from stressform.cli import main
from stressform.errors import InputError
from stressform.examples import EXAMPLES_DIR
from stressform.geometry.drawing import drawing_contours
from stressform.geometry.primitives import rectangle_mesh
from stressform.methods.engrave import patterns as pt
from stressform.methods.engrave import pipeline as pl
from stressform.methods.engrave.layout import mirror, mirror_partners, restricted_voronoi, symmetric_sites
from stressform.problem import load_problem

from test_engrave_pipeline import PLATE, _write_problem

#: |fit| on the contours, in units of the enclosing radius: the fit interpolates its contour
#: samples exactly; between samples and through the tabulated (bicubic Hermite) form the patterns
#: evaluate, measured 1.0e-3 next to the drops' tips (corners, where the TPS is only C1) and
#: below 1.1e-4 elsewhere (2026-12-25) -- 5 micrometres on a 5 mm pattern.
CONTOUR_TOL = 2e-3


def _ring(R=1.0, r=0.4, n=96, shift=0.2):
    th = np.linspace(0, 2 * np.pi, n, endpoint=False)
    outer = np.column_stack([R * np.cos(th), R * np.sin(th)])
    inner = np.column_stack([shift + r * np.cos(th), r * np.sin(th)])
    return [outer, inner]


def _dense(c, per=7):
    """Points along every edge of the closed loop ``c`` (``per`` per edge, vertices excluded)."""
    t = (np.arange(1, per + 1) / (per + 1))[None, :, None]
    return (c[:, None] + t * (np.roll(c, -1, axis=0) - c)[:, None]).reshape(-1, 2)


def test_tps_fit_reproduces_every_contour_of_three_holes():
    """The three drops of engrave-three-holes.svg: the fit is 0 along every contour (dense points
    between the vertices, the tabulated form) within CONTOUR_TOL of the enclosing radius, negative
    inside each drop, positive between them (the middle) and outside."""
    out = pt.custom_outline(drawing_contours(EXAMPLES_DIR / "engrave-three-holes.svg"))
    assert len(out.offsets) - 1 == 3
    for c in out.contours():
        f, _ = out.interpolate(_dense(c))
        assert np.abs(f).max() < CONTOUR_TOL
        inside, _ = out.interpolate(c.mean(axis=0)[None])
        assert inside[0] < -0.05
    assert out.interpolate(np.zeros((1, 2)))[0][0] > 0.02
    assert out.interpolate(np.array([[1.1, 0.0]]))[0][0] > 0


def test_tps_fit_of_a_contour_with_a_hole():
    """A disk with an off-centre hole (even-odd: the inner contour is a hole): zero on both
    contours within CONTOUR_TOL, positive in the hole (about its radius 0.4 / 1.0 deep at its
    centre, the signed distance's cone tip, which the smooth fit rounds: 0.368 measured, within
    0.05), negative in the band."""
    out = pt.custom_outline(_ring())
    for c in out.contours():
        assert np.abs(out.interpolate(_dense(c))[0]).max() < CONTOUR_TOL
    # normalized: the enclosing circle is the outer circle, so coordinates are unchanged
    assert out.interpolate(np.array([[0.2, 0.0]]))[0][0] == pytest.approx(0.4, abs=0.05)
    assert out.interpolate(np.array([[-0.7, 0.0]]))[0][0] < -0.05


def test_contours_that_cross_are_bad_input():
    """Two overlapping circles cross: InputError naming the contours, one line, exit 2."""
    th = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    a = np.column_stack([np.cos(th), np.sin(th)])
    with pytest.raises(InputError) as err:
        pt.normalized_outline([a, a + [1.0, 0.0]])
    msg = str(err.value)
    assert err.value.exit_code == 2 and "contour 0" in msg and "contour 1" in msg and "\n" not in msg


def _genus(F):
    """Genus of a closed, connected triangle surface: (2 - chi) / 2, chi = V - E + F."""
    E = np.unique(np.sort(np.r_[F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]], axis=1), axis=0)
    return (2 - (len(np.unique(F)) - len(E) + len(F))) // 2


def test_pattern_file_engraves_every_contour(tmp_path):
    """pattern = "custom" with an SVG of three drops, at the start (max_iterations = 0): the method
    records 3 contours from the file, and the printed plate has more through-holes (genus) than
    patterns -- each pattern cuts several holes."""
    (tmp_path / "drops.svg").write_text((EXAMPLES_DIR / "engrave-three-holes.svg").read_text())
    problem = _write_problem(tmp_path, 'pattern = "custom"\npattern_file = "drops.svg"\ncells = 6\n'
                             'volume_fraction = 0.9\nmax_iterations = 0\n')
    res = pl.optimize(problem)
    assert res.method["custom"] == {"source": "drops.svg", "contours": 3, "vertices": 96,
                                    "tps_centers": res.method["custom"]["tps_centers"]}
    assert res.method["status"] == "start" and res.method["iterations"] == 0
    assert _genus(res.solid_faces) > res.method["cells"]


def test_pattern_file_errors_name_the_file(tmp_path, capsys):
    """A missing drawing, and a drawing whose contours cross: exit 2, one line naming the
    problem file, the key and the drawing."""
    _write_problem(tmp_path, 'pattern = "custom"\npattern_file = "nothere.svg"\ncells = 6\n')
    assert main(["run", str(tmp_path / "plate.toml"), "-o", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "plate.toml" in err and "optimize.pattern_file" in err and "nothere.svg" in err
    (tmp_path / "x.svg").write_text('<svg xmlns="http://www.w3.org/2000/svg"><circle r="10"/>'
                                    '<circle cx="5" r="10"/></svg>')
    _write_problem(tmp_path, 'pattern = "custom"\npattern_file = "x.svg"\ncells = 6\n')
    assert main(["run", str(tmp_path / "plate.toml"), "-o", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "optimize.pattern_file (x.svg)" in err and "intersects itself" in err


def test_preview_writes_the_start_without_iterating(tmp_path):
    """stressform run --preview: engraved.stl, report.html (with the layout picture), result.json;
    no analysis and no GCMMA iteration (no history, method.iterations 0, analyses 0, status
    "preview", compliance None), no solid check. Its start is the one max_iterations = 0 analyses:
    the same size fraction within the bisection's resolution 2^-14 (the preview finds it by
    Brent's method in fewer volume evaluations), the same volume within 1e-4 of the shell's."""
    _write_problem(tmp_path, 'pattern = "regular"\ncells = 6\nvolume_fraction = 0.8\nmax_iterations = 40\n')
    out = tmp_path / "preview"
    assert main(["run", str(tmp_path / "plate.toml"), "-o", str(out), "--preview", "--quiet"]) == 0
    doc = json.loads((out / "result.json").read_text())
    assert (out / "engraved.stl").is_file() and (out / "report.html").is_file() and (out / "engrave-grid.vtu").is_file()
    me = doc["method"]
    assert me["iterations"] == 0 and doc["history"] == [] and me["status"] == "preview" and me["analyses"] == 0
    assert doc["metrics"]["compliance"] is None and me["e_over_e0"] is None and "verification" not in doc
    assert "layout: Voronoi cells and pattern centres" in (out / "report.html").read_text()
    assert any("preview" in n for n in doc["notes"])
    # max_iterations = 0 written in the file: the same start, analysed
    problem = _write_problem(tmp_path, 'pattern = "regular"\ncells = 6\nvolume_fraction = 0.8\nmax_iterations = 0\n')
    res = pl.optimize(problem)
    assert res.method["status"] == "start" and res.method["iterations"] == 0 and res.method["analyses"] == 1
    assert abs(res.method["initial_size"] - me["initial_size"]) < 2.0 ** -14
    assert res.method["initial_volume_fraction"] == pytest.approx(me["initial_volume_fraction"], abs=1e-4)
    assert res.method["e_over_e0"] > 1


def test_uniform_fraction_matches_the_bisection():
    """Brent's method on a smooth decreasing volume finds the bisection's root to 2^-14 in fewer
    evaluations than its 14 steps (here a cubic volume law with its root at 0.3)."""
    calls = []

    def volume(lam):
        calls.append(lam)
        return 1.0 - 0.8 * lam - 0.5 * lam ** 3

    target = volume(0.3)
    calls.clear()
    lam = pl.uniform_fraction(volume, target, (1.0, volume(1.0)), (0.0, volume(0.0)), 2.0 ** -14)
    assert abs(lam - 0.3) < 2.0 ** -14 and len(calls) <= 10


def test_preview_needs_an_optimization(tmp_path, capsys):
    """--preview on an analysis-only problem: exit 2, one line saying why."""
    _write_problem(tmp_path, 'pattern = "regular"\n')
    text = (tmp_path / "plate.toml").read_text()
    (tmp_path / "plate.toml").write_text(text[:text.index("[optimize]")])
    assert main(["run", str(tmp_path / "plate.toml"), "-o", str(tmp_path / "o"), "--preview", "--quiet"]) == 2
    assert "--preview" in capsys.readouterr().err


def test_user_direction_global_and_per_face(tmp_path):
    """orientation = "user": on the flat plate (normals +z, R^z = I) a global direction (1, 1, 0)
    gives alpha = pi / 4 at every pattern (eq. 10: alpha = atan2(d . n_y, d . n_x)); a per-face
    file with (1, 0, 0) where the face centroid has x < 20 and (0, 1, 0) elsewhere gives 0 and
    pi / 2 by the centre's side. Angles are not design variables then."""
    problem = _write_problem(tmp_path, 'pattern = "regular"\ncells = 6\norientation = "user"\n'
                             'direction = [1, 1, 0]\n')
    V, F = rectangle_mesh(*PLATE, 20, 8)
    layout = restricted_voronoi(V, F, 6, samples_per_cell=200)
    alpha = pl._user_orientation(problem, problem.options, V, F, layout, band=6.0)
    assert np.allclose(alpha, np.pi / 4, atol=1e-12)
    left = V[F].mean(axis=1)[:, 0] < 20
    rows = np.where(left[:, None], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    np.savetxt(tmp_path / "dirs.txt", rows, header="one direction per face")
    problem = _write_problem(tmp_path, 'pattern = "regular"\ncells = 6\norientation = "user"\n'
                             'direction_file = "dirs.txt"\n')
    alpha = pl._user_orientation(problem, problem.options, V, F, layout, band=6.0)
    expect = np.where(layout.centers[:, 0] < 20, 0.0, np.pi / 2)
    near_split = np.abs(layout.centers[:, 0] - 20) < 1.0
    assert np.allclose(alpha[~near_split], expect[~near_split], atol=1e-12)
    np.savetxt(tmp_path / "dirs.txt", rows[:-1])
    with pytest.raises(InputError, match=rf"optimize\.direction_file: dirs\.txt has {len(F) - 1} rows"):
        pl._user_orientation(problem, problem.options, V, F, layout, band=6.0)


def test_user_centres_are_kept():
    """Given sites: projected onto the mid-surface and kept (no Lloyd iteration); a site off the
    plate (z = 3) lands on it; two equal sites are bad input."""
    V, F = rectangle_mesh(*PLATE, 20, 8)
    sites = np.array([[5, 4, 0], [15, 12, 0], [25, 4, 3.0], [35, 12, 0]], dtype=float)
    layout = restricted_voronoi(V, F, 0, samples_per_cell=200, sites=sites)
    assert layout.iterations == 0 and len(layout.centers) == 4
    assert np.allclose(layout.centers, sites * [1, 1, 0], atol=1e-9)
    with pytest.raises(InputError, match="pattern centre"):
        restricted_voronoi(V, F, 0, samples_per_cell=200, sites=np.r_[sites, sites[:1]])


def test_user_centres_in_a_run(tmp_path):
    """centers = [...] in the problem: the layout has those cells (cells follows them)."""
    problem = _write_problem(tmp_path, 'pattern = "regular"\nvolume_fraction = 0.9\nmax_iterations = 0\n'
                             'centers = [[10, 4, 0], [10, 12, 0], [20, 8, 0], [30, 4, 0], [30, 12, 0]]\n')
    res = pl.optimize(problem)
    assert res.method["cells"] == 5 and res.method["centers"] == "user"
    assert np.allclose(res.layout.centers[:, :2], [[10, 4], [10, 12], [20, 8], [30, 4], [30, 12]], atol=1e-9)


def test_bspline_order_xi_smooths_the_irregular_patterns(tmp_path):
    """bspline_order (xi of eq. 7) reaches the patterns: the irregular pattern's area in its
    cell's plane at the same shift factor s shrinks as xi grows (a B-spline of higher order stays
    farther inside its control polygon, paper Fig. 4(d-e)), and xi = 2 is the polygon through
    the shifted vertices' spline of lowest order (the largest)."""
    V, F = rectangle_mesh(*PLATE, 20, 8)
    layout = restricted_voronoi(V, F, 6, samples_per_cell=200)
    areas = []
    for order in (2, 3, 5):
        problem = _write_problem(tmp_path, f'pattern = "irregular"\ncells = 6\nbspline_order = {order}\n')
        assert problem.options.bspline_order == order
        cells = pt.irregular_cells(layout.centers, layout.frames, layout.polygon_vertices, layout.polygon_offsets,
                                   order=problem.options.bspline_order)
        g = np.linspace(-12, 12, 241)
        X, Y = np.meshgrid(g, g)
        local = np.column_stack([X.ravel(), Y.ravel(), np.zeros(X.size)])
        i = 2
        pts = layout.centers[i] + local @ layout.frames[i]
        v, _ = pt.irregular_pattern(pts, np.full(len(pts), i), layout.centers, layout.frames, cells,
                                    np.full(6, 0.8), THICK)
        areas.append((v < 0).sum() * (g[1] - g[0]) ** 2)
    assert areas[0] > areas[1] > areas[2] > 0


THICK = 2.0


def test_symmetric_sites_and_partners():
    """symmetric_sites mirrors the sites on the plane's positive side and puts those near it on
    it; mirror_partners pairs each with its reflection (an involution), on-plane ones with
    themselves."""
    rng = np.random.default_rng(3)
    sites = np.c_[rng.uniform(0, 40, 12), rng.uniform(0, 16, 12), np.zeros(12)]
    p, n = np.array([0.0, 8.0, 0.0]), np.array([0.0, 2.0, 0.0])
    s = symmetric_sites(sites, p, n, band=1.0)
    partner, dist = mirror_partners(s, p, n)
    assert np.all(partner[partner] == np.arange(len(s))) and dist.max() < 1e-12
    assert np.allclose(mirror(s, p, n)[partner], s, atol=1e-12)


def test_mirror_symmetry_ties_the_design(tmp_path):
    """symmetry = { point = [0, 8, 0], normal = [0, 1, 0] } on the plate (symmetric supports and
    load): after 4 GCMMA iterations every pattern's sizes equal its mirror partner's (to
    round-off: they are one variable), free angles mirror (alpha_m = g - alpha), fewer variables
    than patterns x 3, and the printed solid is its own mirror image within one background
    cube (marching cubes on a lattice that is not symmetric itself)."""
    problem = _write_problem(tmp_path, 'pattern = "regular"\ncells = 8\nvolume_fraction = 0.85\nmax_iterations = 4\n'
                             'symmetry = { point = [0, 8, 0], normal = [0, 1, 0] }\n')
    res = pl.optimize(problem)
    centers = res.layout.centers
    partner, dist = mirror_partners(centers, np.array([0, 8.0, 0]), np.array([0, 1.0, 0]))
    assert dist.max() < 0.5
    d = res.design
    assert np.allclose(d["L1"][partner], d["L1"], rtol=1e-12) and np.allclose(d["L2"][partner], d["L2"], rtol=1e-12)
    g = pl.mirror_angles(res.layout, partner, np.array([0, 8.0, 0]), np.array([0, 1.0, 0]))
    # a mirrored super-ellipse is the same pattern up to a half turn (its symmetry group)
    assert np.allclose(np.sin(2 * (d["alpha"][partner] - (g - d["alpha"]))), 0, atol=1e-9)
    assert res.method["variables"] < 3 * res.method["cells"]
    V = res.solid_vertices
    from scipy.spatial import cKDTree

    gap = cKDTree(V).query(mirror(V, np.array([0, 8.0, 0]), np.array([0, 1.0, 0])))[0]
    cube = res.method["grid"]["super_element_size"] / 3
    assert np.quantile(gap, 0.99) < cube


def test_mirror_symmetry_of_a_dual_custom_design(tmp_path):
    """A dual custom design under symmetry (islands and struts, one GCMMA iteration): every
    island's scale equals its mirror partner's and every strut's width that of the strut at its
    mirror image (itself for a strut across the plane), to round-off: they are one variable."""
    problem = _write_problem(tmp_path, 'pattern = "custom"\ndual = true\ncells = 8\nvolume_fraction = 0.6\n'
                             'max_iterations = 1\noutline = [[0, 0], [2, 0], [2, 1], [1, 2], [0, 1]]\n'
                             'symmetry = { point = [0, 8, 0], normal = [0, 1, 0] }\n')
    res = pl.optimize(problem)
    partner, _ = mirror_partners(res.layout.centers, np.array([0, 8.0, 0]), np.array([0, 1.0, 0]))
    assert np.allclose(res.design["s_x"][partner], res.design["s_x"], rtol=1e-12)
    # each strut's width equals that of the strut at its mirror image (itself for one across the plane)
    a, b, _ = res.layout.strut_segments()
    mid = 0.5 * (a + b)
    from scipy.spatial import cKDTree

    gap, mate = cKDTree(mid).query(mirror(mid, np.array([0, 8.0, 0]), np.array([0, 1.0, 0])))
    assert gap.max() < 1e-6
    w = res.design["strut_L1"]
    assert np.allclose(w[mate], w, rtol=1e-12)
    assert res.method["variables"] < 0.75 * res.method["symmetry"]["variables_full"]


def test_flipped_custom_pattern_is_the_mirror_image_and_its_gradient_exact():
    """custom_pattern(flip=-1) draws the outline mirrored: an asymmetric L-shaped outline in a cell
    at the origin (frame I) turned by alpha equals, mirrored across y = 0, the unflipped pattern
    turned by -alpha (g = 0 on a flat plate: alpha_m = g - alpha) at the mirrored points, to
    round-off; and dP / d(s_x, alpha) of the flipped pattern matches central differences
    (rel 1e-5, h = 1e-6)."""
    out = pt.custom_outline(np.array([[0, 0], [3, 0], [3, 1], [1, 1], [1, 2], [0, 2]], dtype=float))
    centers, frames = np.zeros((1, 3)), np.eye(3)[None]
    rng = np.random.default_rng(5)
    P = np.c_[rng.uniform(-4, 4, (400, 2)), np.zeros(400)]
    cell = np.zeros(400, dtype=np.int64)
    s_x, alpha = np.array([3.0]), np.array([0.4])
    v, _ = pt.custom_pattern(P, cell, centers, frames, out, s_x, alpha, 5.0)
    vm, _ = pt.custom_pattern(P * [1, -1, 1], cell, centers, frames, out, s_x, -alpha, 5.0, flip=np.array([-1.0]))
    assert np.allclose(v, vm, atol=1e-12)
    # without the flip the turned pattern is not the mirror image (the L has no mirror axis)
    vn, _ = pt.custom_pattern(P * [1, -1, 1], cell, centers, frames, out, s_x, -alpha, 5.0)
    assert np.abs(vn - v).max() > 0.1
    _, g = pt.custom_pattern(P, cell, centers, frames, out, s_x, alpha, 5.0, flip=np.array([-1.0]))
    h = 1e-6
    for k, (ds, da) in enumerate(((h, 0.0), (0.0, h))):
        vp, _ = pt.custom_pattern(P, cell, centers, frames, out, s_x + ds, alpha + da, 5.0, flip=np.array([-1.0]))
        vq, _ = pt.custom_pattern(P, cell, centers, frames, out, s_x - ds, alpha - da, 5.0, flip=np.array([-1.0]))
        fd = (vp - vq) / (2 * h)
        assert np.allclose(g[:, k], fd, rtol=1e-5, atol=1e-5 * np.abs(fd).max())


def test_mirror_symmetry_of_an_asymmetric_custom_outline(tmp_path):
    """An L-shaped outline (no mirror axis) under symmetry about y = 8 on the plate, at its start:
    the printed solid is its own mirror image within one background cube -- the partners draw the
    L mirrored."""
    problem = _write_problem(tmp_path, 'pattern = "custom"\ncells = 8\nvolume_fraction = 0.85\nmax_iterations = 0\n'
                             'outline = [[0, 0], [3, 0], [3, 1], [1, 1], [1, 2], [0, 2]]\n'
                             'symmetry = { point = [0, 8, 0], normal = [0, 1, 0] }\n')
    res = pl.optimize(problem, preview=True)
    from scipy.spatial import cKDTree

    V = res.solid_vertices
    gap = cKDTree(V).query(mirror(V, np.array([0, 8.0, 0]), np.array([0, 1.0, 0])))[0]
    assert np.quantile(gap, 0.99) < res.method["grid"]["super_element_size"] / 3
