"""``stressform serve`` in a real browser (issue 27 item 3): Playwright drives Debian's chromium
against a server started on a free port. Open the app, load a shipped shell example, replace its
set-up by a support and a load picked by clicking on the canvas, see an option's error beside it,
run, wait for the verdict, rotate the view (the canvas pixels change), download the STL and check
that it is watertight; upload meshes, grow a selection by feature angle and write it as a box."""

from __future__ import annotations

import io
import socket
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from stressform.problem import tomllib
import trimesh

pytest.importorskip("starlette", reason="the web extra is not installed: pip install -e '.[web]'")
uvicorn = pytest.importorskip("uvicorn", reason="the web extra is not installed: pip install -e '.[web]'")

from stressform.examples import EXAMPLES_DIR  # noqa: E402
from stressform.web.app import create_app, new_token  # noqa: E402
from test_report_viewer import CHROMIUM, CHROMIUM_ARGS, _pixels  # noqa: E402

#: Where the app's shots go for docs/ (set STRESSFORM_WEB_SHOTS=docs/images to refresh them).
SHOTS_ENV = "STRESSFORM_WEB_SHOTS"


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    """A running server over a fresh workspace: (base URL, token, workspace)."""
    ws = tmp_path_factory.mktemp("workspace")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    token = new_token()
    config = uvicorn.Config(create_app(ws, token, port), host="127.0.0.1", port=port, log_level="warning")
    srv = uvicorn.Server(config)
    thread = threading.Thread(target=srv.run, daemon=True)
    thread.start()
    deadline = time.time() + 20
    while not srv.started:
        assert time.time() < deadline, "the server did not start"
        time.sleep(0.05)
    yield f"http://127.0.0.1:{port}", token, ws
    srv.should_exit = True
    thread.join(10)


def test_set_up_run_and_download_in_the_browser(server, tmp_path):
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright not installed: pip install -e '.[dev]'")
    if not Path(CHROMIUM).is_file():
        pytest.skip("chromium not installed: apt-get install chromium (.ci/run installs it)")
    base, token, ws = server
    shots = __import__("os").environ.get(SHOTS_ENV)
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 1000}, accept_downloads=True)
            errors = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            assert page.goto(f"{base}/").status == 403                   # no token: refused
            page.goto(f"{base}/?token={token}")
            page.wait_for_selector("body[data-ready=true]")       # selectors: the app's CSP forbids eval
            assert "token" not in page.url                               # kept as a cookie, not in the address
            page.select_option("#example", "compare-plate")
            page.click("#open-example")
            page.wait_for_selector("body[data-project=compare-plate]")
            # the example's own set-up shows on the model; replace it by clicks
            assert page.locator("#supports li").count() == 1 and page.locator("#loads li").count() == 1
            for table in ("supports", "loads"):
                page.click(f"#{table} li button.delete")
            page.check("input[name=mode][value=sphere]")
            page.fill("#radius", "6")
            at = page.evaluate("window.stressformApp.screenOf(0.5, 8, 0)")         # the plate's left edge
            page.mouse.click(at["x"], at["y"])
            assert "sphere at" in page.inner_text("#selection-info")
            for dof in ("rx", "ry", "rz"):
                page.check(f"#fix input[value={dof}]")
            page.click("#add-support")
            page.check("input[name=mode][value=paint]")                          # a brush of 6 at the free end
            page.fill("#brush", "6")
            at = page.evaluate("window.stressformApp.screenOf(39.5, 8, 0)")
            page.mouse.click(at["x"], at["y"])
            painted = int(page.inner_text("#selection-info").split()[0])
            assert painted > 10
            page.fill("#load-z", "-2.5")
            page.click("#add-load")
            doc = page.evaluate("window.stressformApp.doc()")
            assert list(doc["supports"][0]["select"]) == ["sphere"] and doc["supports"][0]["fix"] == "all"
            sphere = doc["supports"][0]["select"]["sphere"]
            assert sphere["radius"] == 6 and np.allclose(sphere["center"], [0.5, 8, 0], atol=0.05)   # the clicked point
            assert list(doc["loads"][0]["select"]) == ["faces"] and len(doc["loads"][0]["select"]["faces"]) == painted
            if shots:
                page.screenshot(path=str(Path(shots) / "serve-setup.png"))
            # an option out of range: the CLI's own message beside the field; then back
            field = page.locator('.field[data-key="optimize.max_stress"]')
            field.locator("input").fill("-5")
            field.locator("input").dispatch_event("change")
            page.click("#validate")
            field.locator(".error").wait_for()
            assert "max_stress" in field.locator(".error").inner_text()
            field.locator("input").fill("12500000")
            field.locator("input").dispatch_event("change")
            page.click("#run")
            page.wait_for_selector("body[data-job=done], body[data-job=failed], body[data-job=cancelled]",
                                   timeout=240_000)
            assert page.evaluate("document.body.dataset.job") == "done", page.inner_text("#log")
            assert page.evaluate("document.body.dataset.verdict") in ("pass", "fail")
            assert page.inner_text("#verdict").startswith("verdict: ")
            # rotating changes the picture (and selects nothing)
            page.check("input[name=mode][value=faces]")
            page.click("#clear")
            canvas = page.locator("#canvas")
            before = _pixels(canvas.screenshot())
            box = canvas.bounding_box()
            page.mouse.move(box["x"] + 200, box["y"] + 200)
            page.mouse.down()
            page.mouse.move(box["x"] + 330, box["y"] + 260, steps=6)
            page.mouse.up()
            after = _pixels(canvas.screenshot())
            assert np.abs(after - before).sum(axis=2).astype(bool).mean() > 0.01
            assert page.inner_text("#selection-info") == "0 faces selected"
            # the STL downloads and is watertight
            with page.expect_download() as info:
                page.click("#dl-stl")
            stl = tmp_path / "part.stl"
            info.value.save_as(stl)
            mesh = trimesh.load(stl, force="mesh")
            assert len(mesh.faces) > 100 and mesh.is_watertight
            # the problem file the app wrote is the set-up on the page
            written = tomllib.loads((ws / "projects" / "compare-plate" / "problem.toml").read_text())
            assert written["supports"][0]["select"] == doc["supports"][0]["select"]
            assert written["loads"][0]["select"]["faces"] == doc["loads"][0]["select"]["faces"]
            # the report in the page's frame is the interactive one
            frame = page.frame_locator("#report")
            frame.locator("#sf-viewer[data-state=ready]").wait_for(timeout=60_000)
            if shots:
                page.screenshot(path=str(Path(shots) / "serve-result.png"), full_page=True)
            # an uploaded mesh opens as a new project (a 2 mm PLA shell, no supports yet)
            page.set_input_files("#upload", str(EXAMPLES_DIR / "engrave-plate.obj"))
            page.wait_for_selector("body[data-project=engrave-plate]")
            assert (ws / "uploads" / "engrave-plate.obj").is_file()
            assert page.locator("#supports li").count() == 0
            # growing by feature angle on a box: one click selects its top side (two triangles), the
            # bounding-box option writes it as a box selector
            box_stl = tmp_path / "box.stl"
            trimesh.creation.box(extents=(10, 10, 10)).export(box_stl)
            page.set_input_files("#upload", str(box_stl))
            page.wait_for_selector("body[data-project=box]")
            page.check("input[name=mode][value=grow]")
            at = page.evaluate("window.stressformApp.screenOf(1, 1, 5)")
            page.mouse.click(at["x"], at["y"])
            assert page.inner_text("#selection-info") == "2 faces selected"
            page.check("#as-box")
            page.click("#add-support")
            sel = page.evaluate("window.stressformApp.doc()")["supports"][0]["select"]["box"]
            assert np.allclose(sel["min"], [-5, -5, 5], atol=0.01) and np.allclose(sel["max"], [5, 5, 5], atol=0.01)
            assert not errors, errors
        finally:
            browser.close()
