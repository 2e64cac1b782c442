"""Issue 22's correction loop for ``reinforce``: the per-block stress factor of the cell
optimization (``optimize_cells(stress_factor=..., initial=...)``), which blocks the workflow
corrects (over-limit solid nodes inside a rib; the skin is not a block's), and the loop on
shelf-small, whose excess lies in the skin at the ends of rib stubs (nothing a block factor can
correct: the round says so and the loop stops there).
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from stressform.geometry.primitives import rectangle_mesh
from stressform.methods.reinforce.global_local import optimize_cells
from stressform.workflow.reinforce import RIB_CLEARANCE, _rib_nodes

E, SIGMA0 = 2e9, 30e6
EXAMPLES = Path(__file__).resolve().parents[1] / "src" / "stressform" / "examples"


def _bending(**kw):
    """A 1 m square plate of 8 x 8 x 2 sub-cells clamped on its edges under 10 kPa (SI)."""
    V, F = rectangle_mesh(1.0, 1.0, 8, 8)
    edge = (V[:, 0] < 1e-9) | (V[:, 0] > 1 - 1e-9) | (V[:, 1] < 1e-9) | (V[:, 1] > 1 - 1e-9)
    fixed = np.zeros((len(V), 3), bool)
    fixed[edge] = True
    f = np.zeros((len(V), 3))
    f[:, 2] = -1e4 / len(V)
    return V, F, optimize_cells(V, F, fixed, f, youngs_modulus=E, stress_limit=SIGMA0, max_height=0.05,
                                max_iterations=15, **kw)


@pytest.fixture(scope="module")
def plates():
    V, F, plain = _bending()
    c = np.ones((len(F), 3))
    c[: len(F) // 2] = 2.0                                   # half the sub-cells: their stress counts twice
    _, _, cold = _bending(stress_factor=c)
    _, _, warm = _bending(stress_factor=c, initial=(plain.widths, plain.heights))
    return plain, c, cold, warm


def test_stress_factor_is_met_exactly(plates):
    """c x block stress <= sigma_0 in the final solve: the blocks with c = 2 stay within sigma_0 / 2
    (stress_ratio is the factored ratio), and more material is needed than without the factor."""
    plain, c, cold, warm = plates
    assert plain.stress_factor is not None and np.all(plain.stress_factor == 1.0)
    for r in (cold, warm):
        assert np.array_equal(r.stress_factor, c)
        assert np.nanmax(r.stress_ratio) <= 1.0 + 1e-9
        own = r.stress_ratio / c                                # the beam model's sigma / sigma_0
        assert np.nanmax(own[c == 2.0]) <= 0.5 + 1e-9
        assert r.volume > plain.volume * 1.05


def test_warm_start_begins_at_the_given_design(plates):
    plain, _, _, warm = plates
    assert warm.history[0]["volume"] == pytest.approx(plain.volume, rel=1e-9)
    assert warm.history[0]["phase"] == "init"


def test_rib_nodes_inside_a_rib_not_its_foot():
    """One block on the side (0,0,0)-(1,0,0) mm, 0.5 mm wide, h = 2 mm on a 0.5 mm shell: a node
    high in the rib is the block's; the skin's face beside it, the rib's foot and a node beyond its
    half width are not."""
    V = np.array([[0.0, 0, 0], [1.0, 0, 0], [0.0, 1, 0]])
    widths = np.array([[0.5e-3, 0.0, 0.0]])
    heights = np.array([[2e-3, 0.0, 0.0]])
    res = SimpleNamespace(cell_mesh=SimpleNamespace(vertices=V, triangles=np.array([[0, 1, 2]])),
                          active=np.array([True]), cells=SimpleNamespace(widths=widths, heights=heights),
                          method={"shell_thickness": 0.5e-3})
    problem = SimpleNamespace(length_to_si=1e-3)
    z_in = 0.25e-3 + RIB_CLEARANCE * 2e-3 + 0.2e-3
    points = np.array([[0.5e-3, 0.1e-3, z_in],             # in the rib
                       [0.5e-3, 0.1e-3, -z_in],            # the other side of the mid-surface: in the rib too
                       [0.5e-3, 0.1e-3, 0.25e-3],           # the rib's foot / skin face
                       [0.5e-3, 0.4e-3, z_in],              # beyond the half width
                       [0.5e-3, 0.1e-3, 1.6e-3]])           # above the rib's top
    block, node = _rib_nodes(problem, res, points, widths * heights > 0)
    assert sorted(node.tolist()) == [0, 1] and set(block.tolist()) == {0}


def test_shelf_small_passes_after_correcting_its_skin(tmp_path):
    """shelf-small (issue 22 acceptance): the first check exceeds 20 MPa in the base shell beside the
    ribs near the brackets (1.355 x, measured 2026-12-24), where the beam model's skin reads a
    fraction of it; one round gives those sub-cells the solid / model skin factor, the skin bound
    thickens their walls (repairing the current design, only adding material) and the next check is
    within 2% of the limit (0.853 x): verdict pass, the history tagged with both rounds."""
    import json

    from stressform.problem import load_problem
    from stressform.workflow import run

    r = run(load_problem(EXAMPLES / "shelf-small.toml"), out=tmp_path)
    result = json.loads((tmp_path / "result.json").read_text())
    rounds = result["correction"]["rounds"]
    first, last = rounds[0], rounds[-1]
    assert first["stress_ratio"] > 1.02 and first["corrected_sub_cells"] > 0 and first["skin_nodes"] > 0
    assert last["kept"] and last["stress_ratio"] <= 1.02 and last["volume"] > first["volume"]
    assert {h["round"] for h in result["history"]} == set(range(1, len(rounds) + 1))
    assert r.verdict["status"] == "pass"
    # the corrected round is the previous design repaired: its status and console line say so (it
    # read "0 iterations + 0 repair (max_iterations, infeasible cells)" on this passing part)
    from stressform.workflow import workflow_for

    problem = load_problem(EXAMPLES / "shelf-small.toml")
    assert result["method"]["status"].startswith("corrected")
    line = workflow_for(problem).summary(result, problem, tmp_path)[0]
    assert "corrected design" in line and "max_iterations" not in line, line

