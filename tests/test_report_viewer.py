"""The report's interactive 3D view (issue 27): the scene's data (decimation, fields per case,
three.js inlined under the CSP) and, in real headless Chromium driven by Playwright, a report of
each method with two load cases: the WebGL canvas is not blank, the case tabs change its colours,
the deformation slider moves the part, dragging rotates it, and nothing is fetched; without WebGL
the page says so and keeps its pictures."""

from __future__ import annotations

import base64
import copy
import hashlib
import io
import json
import os
import re
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest
import trimesh

import stressform
from stressform.problem import tomllib
from stressform.examples import EXAMPLES_DIR
from stressform.report.scene import (ENVELOPE, Scene, cluster_decimate, three_source)

VENDOR = Path(stressform.__file__).parent / "report" / "vendor"
CHROMIUM = "/usr/bin/chromium"
#: Chromium flags for the tests: no sandbox (containers), no GPU but SwiftShader's software WebGL,
#: and none of the browser's own network traffic (so every request seen is the page's).
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--use-gl=angle", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]


# ----------------------------------------------------------------------------------------------
# The scene's data
# ----------------------------------------------------------------------------------------------

def test_vendored_three_matches_its_recorded_sha256_and_pin():
    """The vendored build is the one SHA256SUMS records, of the version package.json pins."""
    sums = dict(line.split()[::-1] for line in (VENDOR / "SHA256SUMS").read_text().splitlines())
    for name, digest in sums.items():
        assert hashlib.sha256((VENDOR / name).read_bytes()).hexdigest() == digest, name
    pin = json.loads((Path(__file__).parents[1] / "package.json").read_text())["dependencies"]["three"]
    assert (VENDOR / "THREE-VERSION").read_text().strip() == pin
    assert "MIT" in (VENDOR / "THREE-LICENSE").read_text()


def test_three_becomes_a_plain_script_with_no_import_or_export():
    src = three_source()
    assert src.rstrip().endswith("};") and "const THREE={" in src
    tail = src[src.rindex("const THREE={"):]
    assert "WebGLRenderer:" in tail and "BufferGeometry:" in tail
    assert not re.search(r"\bexport\s*\{", src) and "import(" not in src


def test_cluster_decimation_keeps_the_shape_under_the_cap():
    """A 81,920-triangle sphere decimated to <= 5,000 triangles: the cap holds, every coarse vertex
    stays within a cell size of the unit sphere, and ``kept`` / ``cluster`` index the original."""
    s = trimesh.creation.icosphere(subdivisions=6)
    V, F = np.asarray(s.vertices), np.asarray(s.faces)
    Vd, Fd, cluster, kept = cluster_decimate(V, F, 5000)
    assert 1000 < len(Fd) <= 5000
    assert np.abs(np.linalg.norm(Vd, axis=1) - 1).max() < 0.08
    assert cluster.shape == (len(V),) and kept.max() < len(F)
    assert np.array_equal(Fd, cluster[F[kept]])
    same = cluster_decimate(V, F, len(F))
    assert same[1] is not None and len(same[1]) == len(F)


def test_a_decimated_layer_says_so_and_keeps_the_full_colour_range():
    s = trimesh.creation.icosphere(subdivisions=6)
    V, F = np.asarray(s.vertices), np.asarray(s.faces)
    scene = Scene("mm", ["a", "b"])
    layer = scene.add_surface("ball", V, F, [{"name": "z", "unit": "mm", "values": {"a": V[:, 2], "b": -2 * V[:, 2]}}],
                              displacement={"a": 0.01 * V, "b": -0.01 * V}, max_faces=4000)
    assert layer["decimated"] == {"from": len(F), "to": layer["faces"]} and layer["faces"] <= 4000
    f = layer["fields"][0]
    assert (f["min"], f["max"]) == pytest.approx((-2.0, 2.0), abs=1e-6)          # the full mesh's range
    env = np.frombuffer(base64.b64decode(f["values"][ENVELOPE]), "<f4")
    assert len(env) == layer["vertices"] and env.max() <= 2.0 + 1e-6
    assert scene.cases == ["a", "b", ENVELOPE]
    scene.layers[0]["name"] = "</script><!--<script>"
    assert "<" not in scene.to_json() and json.loads(scene.to_json())["layers"][0]["name"] == "</script><!--<script>"


# ----------------------------------------------------------------------------------------------
# Reports of each method, two load cases, in headless Chromium
# ----------------------------------------------------------------------------------------------

def _two_cases(name: str, options: dict | None = None) -> dict:
    """The shipped example ``name`` as a dict with its first load in two cases: "down" as given and
    "side" the same force turned to +y and halved (a pressure: halved); ``options`` override
    ``[optimize]``."""
    doc = tomllib.loads((EXAMPLES_DIR / f"{name}.toml").read_text())
    doc.pop("check", None)
    load = doc["loads"][0]
    side = copy.deepcopy(load)
    if "pressure" in load:
        side["pressure"] = 0.5 * load["pressure"]
    else:
        key = next(k for k in ("force", "traction") if k in load)
        side[key] = [0.0, -0.5 * load[key][2], 0.0]
    side.update({"name": "side", "case": "side"})
    load.update({"case": "down"})
    doc["loads"] = [load, side]
    doc["optimize"].update(options or {})
    return doc


METHOD_CASES = {
    "thickness": ("compare-plate", {}),
    "reinforce": ("shelf-small", {}),
    "engrave": ("engrave-plate", {"max_iterations": 3, "cells": 4}),
    "truss": ("truss-bar-coarse", {}),
}


@pytest.fixture(scope="module")
def method_reports(tmp_path_factory):
    """report.html of each method on its small example with two load cases (unverified, but
    thickness, whose check takes seconds)."""
    out = {}
    for method, (name, options) in METHOD_CASES.items():
        problem = stressform.load_problem(_two_cases(name, options), base_dir=EXAMPLES_DIR, name=f"{name}-2cases")
        folder = tmp_path_factory.mktemp(method)
        stressform.run(problem, out=folder, verify=method == "thickness")
        out[method] = folder / "report.html"
    return out


@pytest.fixture(scope="module")
def playwright():
    """Playwright's entry point, skipping where it or Debian's chromium is missing."""
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright not installed: pip install -e '.[dev]'")
    if not Path(CHROMIUM).is_file():
        pytest.skip("chromium not installed: apt-get install chromium (.ci/run installs it)")
    with sync_api.sync_playwright() as p:
        yield p


@pytest.fixture(scope="module")
def browser(playwright):
    b = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
    yield b
    b.close()


def _pixels(png: bytes) -> np.ndarray:
    img = mpimg.imread(io.BytesIO(png), format="png")
    return np.rint(img[:, :, :3] * 255).astype(np.int16)


def open_report(browser, path: Path):
    """A page on ``path`` with the 3D view settled; its list of requests and CSP / console errors."""
    page = browser.new_page(viewport={"width": 1200, "height": 1000})
    seen = {"requests": [], "errors": []}
    page.on("request", lambda r: seen["requests"].append(r.url))
    page.on("console", lambda m: seen["errors"].append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: seen["errors"].append(str(e)))
    page.goto(path.resolve().as_uri())
    page.wait_for_function("['ready', 'no-webgl', 'error'].includes(document.getElementById('sf-viewer').dataset.state)",
                           timeout=60_000)
    return page, seen


def canvas_shot(page) -> np.ndarray:
    """The canvas's pixels after the next frame has been drawn."""
    frames = page.eval_on_selector("#sf-viewer", "e => Number(e.dataset.frames || 0)")
    page.wait_for_function(f"Number(document.getElementById('sf-viewer').dataset.frames || 0) > {frames - 1}")
    page.wait_for_timeout(100)
    return _pixels(page.locator("canvas.sf-canvas").screenshot())


def drawn(img: np.ndarray) -> np.ndarray:
    """Where the canvas is not white background."""
    return (img < 245).any(axis=2)


@pytest.mark.parametrize("method", list(METHOD_CASES))
def test_report_3d_view_in_headless_chromium(method, method_reports, browser):
    page, seen = open_report(browser, method_reports[method])
    try:
        assert page.eval_on_selector("#sf-viewer", "e => e.dataset.state") == "ready", seen["errors"]
        shots = os.environ.get("STRESSFORM_WEB_SHOTS")      # docs/images: pictures of the view for the docs
        if shots and method in ("thickness", "truss"):
            canvas_shot(page)
            page.locator("#sf-viewer").screenshot(path=str(Path(shots) / f"report-3d-{method}.png"))
        # a stress legend (of a shown layer) says its values are the surface's nodal averages, not
        # the verdict's figure; the thickness report shows its part's stress first
        for sel in page.locator(".sf-layers select").all():
            stress = [o for o in sel.locator("option").all_inner_texts() if o.startswith("von Mises")]
            if stress:
                sel.select_option(label=stress[0])
        legend = page.inner_text(".sf-legend")
        assert ("von Mises" in legend) >= (method == "thickness"), legend
        if "von Mises" in legend:
            assert "the verdict (banner) checks the element stresses" in legend, legend
        # colour by a field of each case where a layer has one (a displacement)
        for sel in page.locator(".sf-layers select").all():
            options = sel.locator("option").all_inner_texts()
            pick = [o for o in options if o.startswith("displacement")]
            if pick:
                sel.select_option(label=pick[0])
        tabs = page.locator(".sf-tabs button")
        assert tabs.all_inner_texts() == ["down", "side", "envelope"]
        shots = {}
        for case in ("down", "side", "envelope"):
            page.click(f".sf-tabs button[data-case='{case}']")
            assert page.eval_on_selector("#sf-viewer", "e => e.dataset.case") == case
            shots[case] = canvas_shot(page)
        img = shots["down"]
        assert drawn(img).mean() > 0.02, f"{method}: the canvas is blank"
        colours = np.unique(img[drawn(img)].reshape(-1, 3), axis=0)
        assert len(colours) > 50, f"{method}: {len(colours)} colours"
        # another case colours the part differently (the same camera, the same layers)
        assert np.abs(shots["down"] - shots["side"]).sum(axis=2).astype(bool).mean() > 0.002
        # the deformed shape (each model with a displacement field) and a rotation change the picture
        page.click(".sf-tabs button[data-case='down']")
        assert page.is_enabled("input.sf-deform") == (method != "engrave")   # unverified engrave: none
        if method != "engrave":
            before = canvas_shot(page)
            page.evaluate("window.stressformView.setDeform(3)")
            assert np.abs(canvas_shot(page) - before).sum(axis=2).astype(bool).mean() > 0.002
        box = page.locator("canvas.sf-canvas").bounding_box()
        before = canvas_shot(page)
        page.mouse.move(box["x"] + 300, box["y"] + 300)
        page.mouse.down()
        page.mouse.move(box["x"] + 420, box["y"] + 340, steps=5)
        page.mouse.up()
        assert np.abs(canvas_shot(page) - before).sum(axis=2).astype(bool).mean() > 0.01
        # legends in the problem's units, the page's own file only, no errors
        legend = page.inner_text(".sf-legend")
        assert "[MPa]" in legend or "[N]" in legend or "[mm]" in legend, legend
        assert [u for u in seen["requests"] if not u.startswith("file:")] == []
        assert len(seen["requests"]) == 1, seen["requests"]
        assert not seen["errors"], seen["errors"]
        assert page.eval_on_selector("body", "b => b.dataset.imagesOk") == "true"
    finally:
        page.close()
    size = method_reports[method].stat().st_size
    assert size < 20e6, f"{method}: report.html is {size / 1e6:.1f} MB"


def test_without_webgl_the_page_keeps_its_pictures(method_reports, playwright):
    """A browser without WebGL: the view says so, the static pictures remain (issue 27's fallback)."""
    b = playwright.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox", "--disable-gpu", "--disable-webgl",
                                                                    "--disable-3d-apis", "--disable-background-networking"])
    try:
        page, seen = open_report(b, method_reports["thickness"])
        assert page.eval_on_selector("#sf-viewer", "e => e.dataset.state") == "no-webgl"
        assert "WebGL is not available" in page.inner_text("#sf-viewer")
        assert page.eval_on_selector("body", "b => b.dataset.imagesOk") == "true"
        assert int(page.eval_on_selector("body", "b => b.dataset.imagesCount")) >= 2
        assert [u for u in seen["requests"] if not u.startswith("file:")] == []
    finally:
        b.close()


def test_convergence_axes_have_no_offset_and_whole_iterations():
    """The issue's complaint: a volume history of 1.296e-5 +- 1e-9 was labelled "1e-9+1.296e-5" and
    the iterations ticked at 1.2; with ``plain_axes`` the ticks read as they are."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from stressform.report.html import plain_axes

    fig = Figure()
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    ax.plot([1, 2, 3], [1.296e-5, 1.296e-5 + 1e-9, 1.296e-5 + 2e-9])
    plain_axes(ax)
    fig.canvas.draw()
    assert "+" not in ax.yaxis.get_offset_text().get_text()
    ticks = [t for t in ax.get_xticks() if 1 <= t <= 3]
    assert ticks and all(float(t).is_integer() for t in ticks)


def test_a_report_of_large_meshes_stays_under_20_mb(tmp_path):
    """Three 327,680-triangle layers, each with stress and displacement fields for two cases (and the
    envelope) and both cases' displacements: decimated to fit ``MAX_LAYER_BYTES`` each, the whole
    report.html (three.js, pictures none) under the issue's ~20 MB, and the page says so."""
    from stressform.report.html import write_report
    from stressform.report.scene import MAX_LAYER_BYTES

    s = trimesh.creation.icosphere(subdivisions=7)
    V, F = np.asarray(s.vertices) * 50, np.asarray(s.faces)
    scene = Scene("mm", ["a", "b"])
    for k in range(3):
        vm = {"a": np.abs(V[:, 0]) + k, "b": np.abs(V[:, 1])}
        u = {"a": 1e-3 * V, "b": -1e-3 * V}
        layer = scene.add_surface(f"layer {k}", V, F, [
            {"name": "von Mises stress", "unit": "MPa", "values": vm, "clip": True},
            {"name": "displacement", "unit": "mm", "values": {c: np.linalg.norm(d, axis=1) for c, d in u.items()}}],
            displacement=u)
        assert layer["decimated"]["from"] == len(F) and layer["faces"] < 120_000
        size = sum(len(x) for x in (layer["V"], layer["F"])) + sum(
            len(v) for f in layer["fields"] for v in f["values"].values()) + sum(map(len, layer["displacement"].values()))
        assert size < 1.1 * MAX_LAYER_BYTES
    path = tmp_path / "report.html"
    write_report(path, title="large", problem_summary={}, metrics_table={}, pictures=[], scene=scene)
    text = path.read_text()
    print(f"report of three large layers: {path.stat().st_size / 1e6:.1f} MB")
    assert path.stat().st_size < 20e6, path.stat().st_size
    assert text.count("shown decimated for the view") == 3
