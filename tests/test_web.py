"""``stressform serve`` (issue 27 item 2): the token and Host checks, the workspace's walls (path
traversal in upload names and download paths, oversize uploads), the problem file the app writes
(selector for selector the hand-written one, and the same run from the command line), errors tied
to their keys, and the one-at-a-time run queue. In-process through Starlette's test client; the
browser test is tests/test_web_browser.py."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import numpy as np
import pytest

from stressform.problem import tomllib

pytest.importorskip("starlette", reason="the web extra is not installed: pip install -e '.[web]'")
pytest.importorskip("httpx", reason="starlette's test client needs httpx (dev extra)")

from starlette.testclient import TestClient  # noqa: E402

from stressform.examples import EXAMPLES_DIR  # noqa: E402
from stressform.web.app import create_app  # noqa: E402
from stressform.web.problemfile import field_errors, problem_toml  # noqa: E402
from stressform.web.workspace import Workspace, WorkspaceError, safe_name  # noqa: E402

PORT = 8765
TOKEN = "test-token-0123456789"
BASE = f"http://127.0.0.1:{PORT}"


@pytest.fixture
def client(tmp_path):
    ws = tmp_path / "ws"
    app = create_app(ws, TOKEN, PORT, max_upload=1000)
    with TestClient(app, base_url=BASE) as c:
        c.cookies.set("stressform_token", TOKEN)
        c.workspace = ws
        yield c


# ----------------------------------------------------------------------------------------------
# Token and Host
# ----------------------------------------------------------------------------------------------

def test_missing_or_wrong_token_is_refused(tmp_path):
    app = create_app(tmp_path / "ws", TOKEN, PORT)
    with TestClient(app, base_url=BASE) as c:
        for path in ("/", "/api/examples", "/static/app.js", "/files/x.stl"):
            r = c.get(path)
            assert r.status_code == 403 and "token" in r.text, path
            assert c.get(path, params={"token": "wrong"}).status_code == 403
        assert c.post("/api/open", json={"example": "compare-plate"}).status_code == 403
        r = c.get("/", params={"token": TOKEN}, follow_redirects=False)          # the token once: a cookie
        assert r.status_code == 303 and "stressform_token" in r.headers["set-cookie"]
        assert "httponly" in r.headers["set-cookie"].lower()
        assert c.get("/api/examples", headers={"Authorization": f"token {TOKEN}"}).status_code == 200


def test_a_foreign_host_header_is_refused_even_with_the_token(client):
    for host in ("evil.example.com", f"evil.example.com:{PORT}", "127.0.0.1:9999", f"attacker.127.0.0.1.nip.io:{PORT}"):
        r = client.get("/api/examples", headers={"Host": host})
        assert r.status_code == 403 and "Host" in r.text, host
    assert client.get("/api/examples", headers={"Host": f"localhost:{PORT}"}).status_code == 200
    assert client.get("/api/examples").status_code == 200


# ----------------------------------------------------------------------------------------------
# The workspace's walls
# ----------------------------------------------------------------------------------------------

def test_download_paths_cannot_leave_the_workspace(client, tmp_path):
    secret = tmp_path / "secret.txt"
    secret.write_text("not yours")
    (client.workspace / "inside.txt").write_text("yours")
    assert client.get("/files/inside.txt").text == "yours"
    for path in ("../secret.txt", "..%2Fsecret.txt", "%2E%2E/secret.txt", "projects/../../secret.txt",
                 "%2Fetc%2Fpasswd", "/etc/passwd"):
        r = client.get(f"/files/{path}")
        assert r.status_code in (403, 404) and "not yours" not in r.text, path
    (client.workspace / "link.txt").symlink_to(secret)             # a link out is outside too
    assert client.get("/files/link.txt").status_code == 403


def test_upload_names_are_sanitized_and_cannot_traverse(client):
    mesh = b"solid t\nendsolid t\n"
    r = client.post("/api/upload", params={"name": "../../evil.stl"}, content=mesh)
    assert r.status_code == 200 and r.json()["mesh"] == "uploads/evil.stl"
    assert (client.workspace / "uploads" / "evil.stl").is_file()
    assert not (client.workspace.parent / "evil.stl").exists()
    r = client.post("/api/upload", params={"name": "..\\..\\x y$(rm).obj"}, content=mesh)
    assert r.json()["mesh"] == "uploads/x_y_rm_.obj"
    for bad in ("notes.txt", "..", ".hidden", "a.stl.exe"):
        r = client.post("/api/upload", params={"name": bad}, content=mesh)
        assert r.status_code == 400, bad


def test_an_upload_over_the_limit_is_refused_with_a_message(client):
    r = client.post("/api/upload", params={"name": "big.stl"}, content=b"x" * 5000)     # limit: 1000 bytes
    assert r.status_code == 413 and "larger than the limit" in r.json()["error"]
    assert not list((client.workspace / "uploads").glob("*big*")) if (client.workspace / "uploads").is_dir() else True

    async def chunks():                       # no Content-Length: the stream itself is counted
        for _ in range(10):
            yield b"x" * 200

    import asyncio

    ws = Workspace(client.workspace)
    with pytest.raises(WorkspaceError, match="larger than the limit"):
        asyncio.run(ws.save_upload("streamed.stl", chunks(), limit=1000))
    assert not any(p.name.startswith(".streamed") or p.name == "streamed.stl" for p in (client.workspace / "uploads").iterdir())


def test_safe_name():
    assert safe_name("a/b/c.stl") == "c.stl" and safe_name("C:\\x\\part 1.OBJ") == "part_1.OBJ"
    with pytest.raises(WorkspaceError):
        safe_name("../..")
    with pytest.raises(WorkspaceError):
        safe_name("x.exe", (".stl",))


def test_a_problem_mesh_outside_the_workspace_is_refused(client):
    r = client.post("/api/open", json={"example": "compare-plate"})
    doc = r.json()["doc"]
    doc["geometry"]["mesh"] = "../../../outside.obj"
    r = client.post("/api/validate", json={"project": "compare-plate", "doc": doc})
    assert r.status_code == 403 and "outside the workspace" in r.json()["error"]


# ----------------------------------------------------------------------------------------------
# The problem file the app writes
# ----------------------------------------------------------------------------------------------

HAND_WRITTEN = """
[geometry]
mesh = "engrave-plate.obj"
kind = "shell"
units = "mm"
thickness = 2.0

[material]
preset = "PLA"

[[supports]]
name = "wall"
select = { faces = [0, 1, 2, 3] }
fix = "all"

[[supports]]
name = "side"
select = { sphere = { center = [0.0, 8.0, 0.0], radius = 5.0 } }
fix = ["z"]

[[loads]]
name = "tip"
select = { box = { min = [37.5, -1.0, -1.0], max = [40.1, 17.0, 1.0] } }
force = [0.0, 0.0, -2.5]
"""


def _clicked_doc(opened: dict) -> dict:
    """The set-up the page posts after these clicks: faces 0-3 clicked and "add support" (x y z rx
    ry rz ticked), a sphere of 5 at (0, 8, 0) with z ticked, the tip faces boxed with a force."""
    doc = json.loads(json.dumps(opened["doc"]))
    doc["supports"] = [{"name": "wall", "select": {"faces": [0, 1, 2, 3]}, "fix": "all"},
                       {"name": "side", "select": {"sphere": {"center": [0.0, 8.0, 0.0], "radius": 5.0}}, "fix": ["z"]}]
    doc["loads"] = [{"name": "tip", "select": {"box": {"min": [37.5, -1.0, -1.0], "max": [40.1, 17.0, 1.0]}},
                     "force": [0.0, 0.0, -2.5]}]
    doc.pop("optimize", None)
    doc.pop("verdict", None)
    return doc


def test_the_app_writes_the_hand_written_problem_selector_for_selector(client):
    opened = client.post("/api/open", json={"example": "compare-plate"}).json()
    assert opened["ok"] and opened["mesh"]["faces"] > 100
    r = client.post("/api/save", json={"project": "compare-plate", "doc": _clicked_doc(opened)})
    assert r.status_code == 200, r.text
    written = tomllib.loads((client.workspace / "projects" / "compare-plate" / "problem.toml").read_text())
    hand = tomllib.loads(HAND_WRITTEN)
    for table in ("supports", "loads"):
        assert [x["select"] for x in written[table]] == [x["select"] for x in hand[table]]
    assert written == hand
    # reopening shows its selections on the model: the faces each selector selects
    again = client.post("/api/open", json={"problem": "projects/compare-plate/problem.toml"}).json()
    assert again["selections"]["supports"][0] == [0, 1, 2, 3]
    assert len(again["selections"]["supports"][1]) > 0 and len(again["selections"]["loads"][0]) > 0


def test_the_written_problem_runs_the_same_from_the_command_line(client):
    """The app's run (its queue runs ``stressform run``) and a run of the same file typed at the
    shell give the same result.json figures."""
    opened = client.post("/api/open", json={"example": "compare-plate"}).json()
    r = client.post("/api/run", json={"project": "compare-plate", "doc": _clicked_doc(opened)})
    assert r.status_code == 200, r.text
    job = r.json()["job"]["id"]
    events = client.get(f"/api/jobs/{job}/events").text        # streams until the run ends
    assert "event: state" in events and '"done"' in events, events[-2000:]
    status = client.get(f"/api/jobs/{job}").json()
    assert status["state"] == "done" and status["verdict"]["status"] in ("pass", "fail")
    app_result = json.loads((client.workspace / status["outputs"]["result"]).read_text())
    folder = client.workspace / "projects" / "compare-plate"
    cli = subprocess.run([sys.executable, "-m", "stressform", "run", "problem.toml", "-o", "cli-out", "--quiet"],
                         cwd=folder, capture_output=True, text=True, timeout=300)
    assert cli.returncode == 0, cli.stderr
    cli_result = json.loads((folder / "cli-out" / "result.json").read_text())
    for key in ("compliance", "max_displacement", "max_von_mises", "volume"):
        assert cli_result["metrics"][key] == pytest.approx(app_result["metrics"][key], rel=1e-9), key
    assert cli_result["verdict"]["status"] == app_result["verdict"]["status"]
    # a new server on the same workspace (the first one stopped or killed) still has the finished run
    with TestClient(create_app(client.workspace, "another-token", PORT), base_url=BASE) as again:
        again.cookies.set("stressform_token", "another-token")
        last = again.post("/api/open", json={"problem": "projects/compare-plate/problem.toml"}).json()["last_run"]
    assert last["verdict"]["status"] == app_result["verdict"]["status"]
    assert last["outputs"]["report"] == "projects/compare-plate/out/report.html"


def test_validation_errors_name_their_key(client):
    opened = client.post("/api/open", json={"example": "compare-plate"}).json()
    doc = opened["doc"]
    doc["optimize"]["max_stress"] = -5
    doc["supports"][0]["fix"] = ["q"]
    r = client.post("/api/validate", json={"project": "compare-plate", "doc": doc})
    assert r.status_code == 422
    errors = r.json()["errors"]
    assert len(errors) == 1 and errors[0]["key"] in ("supports[0].fix", "optimize.max_stress"), errors
    doc["supports"][0]["fix"] = "all"
    errors = client.post("/api/validate", json={"project": "compare-plate", "doc": doc}).json()["errors"]
    assert errors[0]["key"] == "optimize.max_stress" and "max_stress" in errors[0]["message"]
    assert field_errors("problem.toml: something general", "problem.toml") == [{"key": "", "message": "something general"}]


def test_problem_toml_reads_back_every_shipped_example():
    for path in sorted(EXAMPLES_DIR.glob("*.toml")):
        doc = tomllib.loads(path.read_text())
        assert tomllib.loads(problem_toml(doc)) == doc, path.name
    assert tomllib.loads(problem_toml({"geometry": {"mesh": 'a "b".obj', "units": "mm"}}))["geometry"]["mesh"] == 'a "b".obj'


def test_runs_go_one_at_a_time_and_cancel(tmp_path):
    """Two jobs: the second waits for the first; cancelling a running job ends its process."""
    from stressform.web.jobs import JobQueue

    slow = tmp_path / "slow.py"
    slow.write_text("import sys, time\nprint('step', flush=True)\ntime.sleep(30)\n")
    q = JobQueue(python=sys.executable)
    # a fake "python -m stressform": a script that sleeps, through a python wrapper
    wrapper = tmp_path / "py.sh"
    wrapper.write_text(f"#!/bin/sh\nexec {sys.executable} {slow}\n")
    wrapper.chmod(0o755)
    q.python = str(wrapper)
    (tmp_path / "p.toml").write_text("")
    a = q.submit(tmp_path / "p.toml", tmp_path / "out-a")
    b = q.submit(tmp_path / "p.toml", tmp_path / "out-b")
    deadline = time.time() + 20
    while a.state != "running" or not a.lines:
        assert time.time() < deadline
        time.sleep(0.05)
    assert b.state == "queued"
    q.cancel(b.id)
    assert b.state == "cancelled"
    q.cancel(a.id)
    while a.returncode is None:
        assert time.time() < deadline
        time.sleep(0.05)
    assert a.state == "cancelled" and a.lines == ["step"]


def test_serve_refuses_a_remote_host_and_a_bad_port(capsys):
    from stressform.cli import main

    assert main(["serve", "--host", "0.0.0.0"]) == 2
    assert "--allow-remote" in capsys.readouterr().err
    assert main(["serve", "--port", "70000"]) == 2
    assert "--port 70000" in capsys.readouterr().err


def test_the_example_list_holds_the_shipped_meshes_only(client):
    names = [e["name"] for e in client.get("/api/examples").json()["examples"]]
    assert "compare-plate" in names and "shelf-small" in names
    assert not any(n.startswith(("shared-", "arora-")) for n in names)      # their meshes live outside
    r = client.post("/api/open", json={"example": "shared-cow"})
    assert r.status_code == 404 and "no example" in r.json()["error"]


def test_a_run_cancelled_from_the_page_ends_cancelled(client):
    opened = client.post("/api/open", json={"example": "compare-plate"}).json()
    job = client.post("/api/run", json={"project": "compare-plate", "doc": opened["doc"]}).json()["job"]["id"]
    assert client.post(f"/api/jobs/{job}/cancel").json()["ok"]
    events = client.get(f"/api/jobs/{job}/events").text
    assert events.rstrip().endswith('data: "cancelled"'), events[-500:]
    assert client.get(f"/api/jobs/{job}").json()["state"] == "cancelled"
    assert client.get("/api/jobs/999").status_code == 404
