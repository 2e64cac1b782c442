"""``stressform serve``: a local web app to set up a problem on the 3D model, run it and read its
report (Starlette; DESIGN.md layer ``web``: thin, it calls the problem models and the command line).

Security: the server listens on 127.0.0.1 by default; every request needs the random token it
prints (``?token=...`` once, then a cookie, as Jupyter does) and a ``Host`` header naming the
server itself (a page on another site cannot reach it through DNS rebinding); both refused with
403. Paths come from ``Workspace`` (nothing outside the workspace is read or written), uploads are
size-limited and their names sanitized.

Routes: ``/`` the app; ``/static/*`` its script, style and three.js; ``/api/examples``,
``/api/meshes``, ``/api/open``, ``/api/upload``, ``/api/validate``, ``/api/save``, ``/api/run``,
``/api/jobs/{id}`` (+ ``/events``: server-sent events, ``/cancel``); ``/files/{path}`` a workspace
file (``?download=1`` as an attachment).
"""

from __future__ import annotations

import json
import secrets
import shutil
from importlib import resources
from pathlib import Path

import numpy as np

from ..errors import InputError
from .jobs import JobQueue
from .problemfile import field_errors, problem_toml, selection_faces, validate
from .workspace import MAX_UPLOAD_BYTES, MESH_SUFFIXES, Workspace, WorkspaceError, safe_name

TOKEN_COOKIE = "stressform_token"
PROBLEM_NAME = "problem.toml"
#: The app page's policy: its own scripts and styles only, no frames, no other origin.
APP_CSP = ("default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' data:; connect-src 'self'; "
           "frame-src 'self'; base-uri 'none'; form-action 'none'; frame-ancestors 'none'")
STATIC = {"app.js": "application/javascript", "app.css": "text/css", "index.html": "text/html"}


def new_token() -> str:
    """A random access token (32 bytes, URL-safe)."""
    return secrets.token_urlsafe(32)


class Guard:
    """ASGI middleware: 403 unless the ``Host`` header is one of ``hosts`` and the request carries
    ``token`` (query ``token``, the ``stressform_token`` cookie or ``Authorization: token ...``)."""

    def __init__(self, app, token: str, hosts: set[str]):
        self.app, self.token, self.hosts = app, token, {h.lower() for h in hosts}

    def _allowed(self, scope) -> tuple[bool, str]:
        from starlette.requests import HTTPConnection

        conn = HTTPConnection(scope)
        if conn.headers.get("host", "").lower() not in self.hosts:
            return False, "forbidden: unknown Host header (open the address stressform serve printed)"
        given = (conn.query_params.get("token") or conn.cookies.get(TOKEN_COOKIE)
                 or conn.headers.get("authorization", "").removeprefix("token ").strip())
        if not given or not secrets.compare_digest(given, self.token):
            return False, "forbidden: missing or wrong token (open the address with ?token= that stressform serve printed)"
        return True, ""

    async def __call__(self, scope, receive, send):
        if scope["type"] not in ("http", "websocket"):
            return await self.app(scope, receive, send)
        ok, why = self._allowed(scope)
        if not ok:
            from starlette.responses import PlainTextResponse

            return await PlainTextResponse(why, status_code=403)(scope, receive, send)
        return await self.app(scope, receive, send)


def _static_text(name: str) -> str:
    return (resources.files("stressform.web") / "static" / name).read_text(encoding="utf-8")


def mesh_payload(path: Path, geometry: dict, repair: bool = False) -> dict:
    """A problem's mesh for the app's viewer: ``V`` (mesh units times ``geometry.scale``) and ``F``
    as base64 float32 / uint32, its groups. A shell's mesh is cleaned as the analysis cleans it
    (``build_model``: merged, degenerate and duplicate faces dropped, ``repair`` as the problem's
    ``[analysis]``), so that ``faces`` selectors index the faces the run sees."""
    from ..geometry.mesh_io import read_mesh
    from ..geometry.repair import repair_mesh
    from ..report.scene import b64

    mesh = read_mesh(path)
    if mesh.faces is None or not len(mesh.faces):
        raise InputError(f"{path.name}: no surface triangles (the app opens surface meshes: "
                         f"{' '.join(s[1:].upper() for s in MESH_SUFFIXES)})")
    V = np.asarray(mesh.vertices, np.float64) * float(geometry.get("scale", 1.0))
    F, groups = np.asarray(mesh.faces), mesh.face_groups
    if geometry.get("kind", "shell") == "shell":
        V, F, report = repair_mesh(V, F, kind="shell", split_non_manifold=repair, fill=False,
                                   units=geometry.get("units"), drop_loose=repair, drop_overlaps=repair)
        groups = None if groups is None else np.asarray(groups)[report.face_origin]
    return {"V": b64(V, "<f4"), "F": b64(F, "<u4"), "vertices": len(V), "faces": len(F),
            "groups": list(mesh.group_names), "face_groups": b64(groups, "<u4") if groups is not None else None,
            "_arrays": (V, F, groups, list(mesh.group_names))}


def _default_doc(mesh_name: str) -> dict:
    """A new problem on ``mesh_name``: a 2 mm PLA shell in mm, no supports or loads yet."""
    return {"geometry": {"mesh": mesh_name, "kind": "shell", "units": "mm", "thickness": 2.0},
            "material": {"preset": "PLA"}, "supports": [], "loads": []}


def method_schemas() -> dict:
    """Each method's ``[optimize]`` options (the pydantic models the CLI validates) as JSON schema."""
    from ..options import OPTION_MODELS

    return {name: model.model_json_schema() for name, model in OPTION_MODELS.items()}


def create_app(workspace: str | Path, token: str, port: int, host: str = "127.0.0.1",
               max_upload: int = MAX_UPLOAD_BYTES, jobs: JobQueue | None = None):
    """The Starlette app serving ``workspace`` behind ``Guard`` (hosts: ``host``, 127.0.0.1,
    localhost at ``port``)."""
    from starlette.applications import Starlette
    from starlette.responses import FileResponse, JSONResponse, RedirectResponse, Response, StreamingResponse
    from starlette.routing import Route

    from ..examples import EXAMPLES_DIR, list_examples
    from ..materials import PRESETS
    from ..problem import tomllib

    ws = Workspace(workspace)
    queue = jobs or JobQueue()

    def answered(handler):
        """``handler`` with its one-line errors as JSON answers: a problem's InputError -> 422 with
        the errors by key, WorkspaceError -> its status, another ValueError or KeyError -> 400."""
        async def route(request):
            try:
                return await handler(request)
            except InputError as e:
                return JSONResponse({"ok": False, "error": str(e), "errors": field_errors(str(e), PROBLEM_NAME)},
                                    status_code=422)
            except (WorkspaceError, ValueError, KeyError) as e:
                return JSONResponse({"ok": False, "error": str(e)}, status_code=getattr(e, "status", 400))
        return route

    def project_dir(name: str) -> Path:
        return ws.path(f"projects/{safe_name(name)}")

    def problem_path(project: str) -> Path:
        return project_dir(project) / PROBLEM_NAME

    async def index(request):
        if "token" in request.query_params:          # set the cookie, drop the token from the address bar
            resp = RedirectResponse("/", status_code=303)
            resp.set_cookie(TOKEN_COOKIE, request.query_params["token"], httponly=True, samesite="strict")
            return resp
        return Response(_static_text("index.html"), media_type="text/html",
                        headers={"Content-Security-Policy": APP_CSP, "Cache-Control": "no-store"})

    async def static(request):
        name = request.path_params["name"]
        if name in ("three.js", "viewkit.js"):       # the report's own copies
            from ..report.scene import three_source

            text = three_source() if name == "three.js" else (resources.files("stressform.report") / name).read_text(
                encoding="utf-8")
            return Response(text, media_type="application/javascript")
        if name not in STATIC:
            return Response(f"no static file {name!r}", status_code=404)
        return Response(_static_text(name), media_type=STATIC[name])

    def shipped_examples() -> list[dict]:
        """The shipped examples the app opens: name, kind, method."""
        out = []
        for name in list_examples():
            doc = tomllib.loads((EXAMPLES_DIR / f"{name}.toml").read_text(encoding="utf-8"))
            g = doc.get("geometry", {})
            mesh = EXAMPLES_DIR / g.get("mesh", "")
            # shipped meshes only (not the ../shared ones the bench examples read in place)
            if "/" not in g.get("mesh", "/") and mesh.suffix.lower() in MESH_SUFFIXES and mesh.is_file():
                out.append({"name": name, "kind": g.get("kind"), "method": (doc.get("optimize") or {}).get("method")})
        return out

    async def examples(request):
        return JSONResponse({"examples": shipped_examples(), "materials": list(PRESETS), "methods": method_schemas()})

    async def meshes(request):
        return JSONResponse({"meshes": ws.meshes(),
                             "problems": [p.relative_to(ws.root).as_posix()
                                          for p in sorted(ws.root.glob(f"projects/*/{PROBLEM_NAME}"))]})

    def opened(project: str, doc: dict) -> JSONResponse:
        folder = project_dir(project)
        mesh = folder / doc["geometry"]["mesh"]
        ws.path(ws.relative(mesh), must_exist=True)   # the mesh stays inside the workspace
        payload = mesh_payload(mesh, doc["geometry"], bool((doc.get("analysis") or {}).get("repair", False)))
        V, F, groups, names = payload.pop("_arrays")
        return JSONResponse({"ok": True, "project": safe_name(project), "doc": doc, "mesh": payload,
                             "problem": ws.relative(folder / PROBLEM_NAME),
                             "selections": selection_faces(doc, V, F, groups, names),
                             "last_run": finished_run(folder / "out")})

    async def open_(request):
        """Open an example (copied into projects/<name>/ once), a workspace mesh (copied likewise,
        with a new problem) or a project's problem.toml."""
        body = await request.json()
        if body.get("example"):
            name = safe_name(body["example"])
            if name not in [e["name"] for e in shipped_examples()]:
                raise WorkspaceError(f"no example named {name!r}", 404)
            folder = project_dir(name)
            if not (folder / PROBLEM_NAME).is_file():
                from ..examples import copy_example

                src = copy_example(name, folder)
                src.replace(folder / PROBLEM_NAME)
            doc = tomllib.loads((folder / PROBLEM_NAME).read_text(encoding="utf-8"))
            doc.pop("check", None)
            return opened(name, doc)
        if body.get("mesh"):
            src = ws.path(body["mesh"], must_exist=True)
            name = safe_name(Path(src).stem)
            folder = project_dir(name)
            folder.mkdir(parents=True, exist_ok=True)
            if src.parent != folder:
                shutil.copyfile(src, folder / safe_name(src.name, MESH_SUFFIXES))
            path = folder / PROBLEM_NAME
            doc = (tomllib.loads(path.read_text(encoding="utf-8")) if path.is_file()
                   else _default_doc(safe_name(src.name, MESH_SUFFIXES)))
            return opened(name, doc)
        if body.get("problem"):
            path = ws.path(body["problem"], must_exist=True)
            if path.name != PROBLEM_NAME or path.parent.parent != ws.path("projects"):
                raise WorkspaceError(f"path {body['problem']!r}: open a projects/<name>/{PROBLEM_NAME}", 400)
            return opened(path.parent.name, tomllib.loads(path.read_text(encoding="utf-8")))
        raise WorkspaceError("open: give an example, a mesh or a problem", 400)

    async def upload(request):
        name = request.query_params.get("name", "")
        length = int(request.headers.get("content-length") or 0)
        if length > max_upload:
            raise WorkspaceError(f"upload {name!r}: {length / 2**20:.1f} MB is larger than the limit of "
                                 f"{max_upload / 2**20:.0f} MB (start the server with a larger --max-upload-mb)", 413)
        path = await ws.save_upload(name, request.stream(), max_upload)
        return JSONResponse({"ok": True, "mesh": ws.relative(path)})

    async def _checked(request) -> tuple[str, dict, Path]:
        body = await request.json()
        project, doc = body.get("project", ""), body.get("doc")
        if not isinstance(doc, dict):
            raise WorkspaceError("give the problem as a dictionary of its tables", 400)
        path = problem_path(project)
        if not path.parent.is_dir():
            raise WorkspaceError(f"no project {project!r} (open a mesh or an example first)", 404)
        mesh = str((doc.get("geometry") or {}).get("mesh", ""))
        ws.path(ws.relative(path.parent) + "/" + mesh)     # the problem's mesh stays inside the workspace
        validate(doc, path)
        return project, doc, path

    async def validate_(request):
        await _checked(request)
        return JSONResponse({"ok": True, "errors": []})

    def save(path: Path, doc: dict) -> None:
        from ..files import write_text_atomic

        write_text_atomic(path, problem_toml(doc, "written by stressform serve; run it with: stressform run "
                                                 f"{PROBLEM_NAME}"))

    async def save_(request):
        project, doc, path = await _checked(request)
        save(path, doc)
        return JSONResponse({"ok": True, "problem": ws.relative(path), "toml": path.read_text(encoding="utf-8")})

    async def run(request):
        project, doc, path = await _checked(request)
        save(path, doc)
        job = queue.submit(path, path.parent / "out")
        return JSONResponse({"ok": True, "job": job.summary(), "out": ws.relative(path.parent / "out")})

    def _job(request):
        job = queue.jobs.get(int(request.path_params["id"]))
        if job is None:
            raise WorkspaceError("no such job", 404)
        return job

    def finished_run(out: Path) -> dict | None:
        """The outputs (workspace paths) and verdict of the run in ``out``, None before one ended
        there (read from its result.json: a run survives the server that started it)."""
        result = out / "result.json"
        if not result.is_file():
            return None
        res = json.loads(result.read_text(encoding="utf-8"))
        outputs = {k: ws.relative(out / v) for k, v in res.get("outputs", {}).items()
                   if isinstance(v, str) and (out / v).is_file()}
        return {"outputs": {**outputs, "result": ws.relative(result)}, "verdict": res.get("verdict")}

    async def job_status(request):
        job = _job(request)
        done = finished_run(job.out) if job.state == "done" else None
        return JSONResponse({**job.summary(), "outputs": {}, **(done or {}), "log": job.lines[-40:]})

    async def job_events(request):
        job = _job(request)

        async def stream():
            async for kind, text in queue.events(job.id):
                yield f"event: {kind}\ndata: {json.dumps(text)}\n\n"

        return StreamingResponse(stream(), media_type="text/event-stream", headers={"Cache-Control": "no-store"})

    async def job_cancel(request):
        job = _job(request)
        queue.cancel(job.id)
        return JSONResponse({"ok": True, "job": job.summary()})

    async def files(request):
        path = ws.path(request.path_params["path"], must_exist=True)
        download = request.query_params.get("download") == "1"
        headers = {"Cache-Control": "no-store"}
        if path.suffix == ".html":       # a report keeps its own CSP (nothing fetched); also sent as a header
            from ..report.html import _CSP

            headers["Content-Security-Policy"] = _CSP
        return FileResponse(path, headers=headers, filename=path.name if download else None,
                            content_disposition_type="attachment" if download else "inline")

    post = {"methods": ["POST"]}
    routes = [Route("/", index), Route("/static/{name}", static), Route("/api/examples", answered(examples)),
              Route("/api/meshes", answered(meshes)), Route("/api/open", answered(open_), **post),
              Route("/api/upload", answered(upload), **post), Route("/api/validate", answered(validate_), **post),
              Route("/api/save", answered(save_), **post), Route("/api/run", answered(run), **post),
              Route("/api/jobs/{id:int}", answered(job_status)),
              Route("/api/jobs/{id:int}/events", answered(job_events)),
              Route("/api/jobs/{id:int}/cancel", answered(job_cancel), **post),
              Route("/files/{path:path}", answered(files))]
    app = Starlette(routes=routes)
    hosts = {f"[{h}]:{port}" if ":" in h else f"{h}:{port}" for h in {host, "127.0.0.1", "localhost"}}
    app.state.workspace, app.state.jobs = ws, queue
    return Guard(app, token, hosts)


def serve(workspace: str | Path, port: int = 8765, host: str = "127.0.0.1", max_upload: int = MAX_UPLOAD_BYTES,
          print_url=print) -> None:
    """Run the app with uvicorn until interrupted; prints ``http://HOST:PORT/?token=TOKEN``."""
    import socket

    import uvicorn

    if port == 0:                                     # any free port
        with socket.socket() as s:
            s.bind((host, 0))
            port = s.getsockname()[1]
    token = new_token()
    app = create_app(workspace, token, port, host, max_upload)
    print_url(f"stressform serve: workspace {Path(workspace).resolve()}")
    print_url(f"open http://{host}:{port}/?token={token}")
    uvicorn.run(app, host=host, port=port, log_level="warning")
