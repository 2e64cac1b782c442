// stressform serve: the set-up page. Opens a mesh, lets the user pick faces (click, paint, grow by
// feature angle, sphere), turns each pick into a problem-file selector (faces, group, sphere, box)
// for a support or a load, edits material and method options (validated by the server with the
// CLI's own models), runs the problem with live progress and shows the report. Talks only to its
// own server (same origin, the token cookie).
(function () {
  "use strict";
  const $ = (id) => document.getElementById(id);
  const S = { doc: null, project: null, mesh: null, selected: new Set(), sphere: null, active: null,
              methods: {}, materials: [], job: null, errors: [] };

  // ---------------------------------------------------------------- server
  async function api(path, body) {
    const opts = body === undefined ? {} : { method: "POST", headers: { "Content-Type": "application/json" },
                                             body: JSON.stringify(body) };
    const r = await fetch(path, opts);
    let data = {};
    try { data = await r.json(); } catch (e) { data = { ok: false, error: r.status + " " + r.statusText }; }
    data.status = r.status;
    return data;
  }
  function status(text, bad) { $("status").textContent = text; $("status").classList.toggle("error", !!bad); }
  const decode = SFKit.decode, el = SFKit.el;

  // ---------------------------------------------------------------- 3D view
  const canvas = $("canvas");
  const stage = SFKit.stage(canvas);
  const renderer = stage.renderer, scene = stage.scene, camera = stage.camera;
  const view = { az: -60, el: 30, dist: 1, target: new THREE.Vector3() };
  let object = null;
  const BASE = [0.72, 0.75, 0.8], PICK = [1.0, 0.6, 0.1], SUPPORT = [0.25, 0.3, 0.4], LOAD = [0.85, 0.2, 0.2];

  function render() {
    const w = canvas.clientWidth || 900, h = canvas.clientHeight || 600;
    if (canvas.width !== w || canvas.height !== h) renderer.setSize(w, h, false);
    SFKit.place(camera, view, w, h);
    renderer.render(scene, camera);
  }

  function loadMesh(m) {
    const P = decode(m.V, Float32Array), F = decode(m.F, Uint32Array);
    const nf = F.length / 3;
    const pos = new Float32Array(9 * nf);
    for (let k = 0; k < 3 * nf; k++) {
      const v = F[k];
      pos[3 * k] = P[3 * v]; pos[3 * k + 1] = P[3 * v + 1]; pos[3 * k + 2] = P[3 * v + 2];
    }
    const g = new THREE.BufferGeometry();
    g.setAttribute("position", new THREE.BufferAttribute(pos, 3));
    g.setAttribute("color", new THREE.BufferAttribute(new Float32Array(9 * nf), 3));
    g.computeVertexNormals();
    g.computeBoundingBox();
    if (object) scene.remove(object);
    object = new THREE.Mesh(g, new THREE.MeshLambertMaterial({ vertexColors: true, side: THREE.DoubleSide }));
    scene.add(object);
    // per-face normals, centroids and the edge adjacency (for growing), on vertices welded by
    // position (an STL repeats each corner per triangle)
    const lo = [Infinity, Infinity, Infinity], hi = [-Infinity, -Infinity, -Infinity];
    for (let k = 0; k < P.length; k++) { lo[k % 3] = Math.min(lo[k % 3], P[k]); hi[k % 3] = Math.max(hi[k % 3], P[k]); }
    const extent = Math.max(1e-30, hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]);
    const weld = new Map(), canon = new Uint32Array(P.length / 3);
    for (let v = 0; v < P.length / 3; v++) {
      const key = [0, 1, 2].map((a) => Math.round(P[3 * v + a] / (1e-7 * extent))).join(",");
      if (!weld.has(key)) weld.set(key, v);
      canon[v] = weld.get(key);
    }
    const normal = new Float32Array(3 * nf), centroid = new Float32Array(3 * nf);
    const edges = new Map();
    const neighbours = Array.from({ length: nf }, () => []);
    const a = new THREE.Vector3(), b = new THREE.Vector3(), c = new THREE.Vector3();
    for (let f = 0; f < nf; f++) {
      a.fromArray(pos, 9 * f); b.fromArray(pos, 9 * f + 3); c.fromArray(pos, 9 * f + 6);
      const n = new THREE.Vector3().subVectors(b, a).cross(new THREE.Vector3().subVectors(c, a)).normalize();
      normal.set([n.x, n.y, n.z], 3 * f);
      centroid.set([(a.x + b.x + c.x) / 3, (a.y + b.y + c.y) / 3, (a.z + b.z + c.z) / 3], 3 * f);
      for (let i = 0; i < 3; i++) {
        const u = canon[F[3 * f + i]], v = canon[F[3 * f + (i + 1) % 3]];
        const key = u < v ? u + "," + v : v + "," + u;
        const other = edges.get(key);
        if (other === undefined) edges.set(key, f);
        else { neighbours[f].push(other); neighbours[other].push(f); }
      }
    }
    const box = g.boundingBox;
    const diag = box.getSize(new THREE.Vector3()).length() || 1;
    S.mesh = { P: P, F: F, nf: nf, normal: normal, centroid: centroid, neighbours: neighbours, diag: diag,
               groups: m.groups || [], faceGroups: m.face_groups ? decode(m.face_groups, Uint32Array) : null };
    box.getCenter(view.target);
    view.dist = 1.7 * diag; view.az = -60; view.el = 30;
    camera.near = diag * 1e-3; camera.far = diag * 100;
    $("brush").value = String(Number((0.05 * diag).toPrecision(2)));
    $("radius").value = String(Number((0.1 * diag).toPrecision(2)));
    paint();
  }

  function paint() {
    if (!object) return;
    const col = object.geometry.getAttribute("color");
    const arr = col.array;
    const kinds = new Array(S.mesh.nf).fill(null);
    (S.selections ? S.selections.supports : []).forEach((ids) => ids.forEach((f) => { kinds[f] = SUPPORT; }));
    (S.selections ? S.selections.loads : []).forEach((ids) => ids.forEach((f) => { kinds[f] = LOAD; }));
    if (S.active) (S.selections[S.active.table][S.active.index] || []).forEach((f) => { kinds[f] = PICK; });
    S.selected.forEach((f) => { kinds[f] = PICK; });
    for (let f = 0; f < S.mesh.nf; f++) {
      const c = kinds[f] || BASE;
      for (let k = 0; k < 3; k++) arr.set(c, 9 * f + 3 * k);
    }
    col.needsUpdate = true;
    $("selection-info").textContent = S.sphere ? "sphere at " + S.sphere.center.map((x) => x.toPrecision(4)).join(", ")
      + ", " + S.selected.size + " faces" : S.selected.size + " faces selected";
    render();
  }

  function pick(ev) {
    const r = canvas.getBoundingClientRect();
    const ndc = new THREE.Vector2(((ev.clientX - r.left) / r.width) * 2 - 1, -((ev.clientY - r.top) / r.height) * 2 + 1);
    const ray = new THREE.Raycaster();
    ray.setFromCamera(ndc, camera);
    const hit = object ? ray.intersectObject(object)[0] : null;
    return hit ? { face: hit.faceIndex, point: hit.point } : null;
  }
  function mode() { return document.querySelector("input[name=mode]:checked").value; }

  function facesWithin(center, radius, allCorners) {
    const out = [];
    const P = S.mesh.P, F = S.mesh.F;
    for (let f = 0; f < S.mesh.nf; f++) {
      let inside = 0;
      for (let i = 0; i < 3; i++) {
        const v = F[3 * f + i];
        const d = Math.hypot(P[3 * v] - center.x, P[3 * v + 1] - center.y, P[3 * v + 2] - center.z);
        if (d <= radius) inside++;
      }
      if (allCorners ? inside === 3 : inside > 0) out.push(f);
    }
    return out;
  }
  function grow(seed) {
    const limit = Math.cos(THREE.MathUtils.degToRad(Number($("angle").value) || 0));
    const n = S.mesh.normal, seen = new Set([seed]), stack = [seed];
    while (stack.length) {
      const f = stack.pop();
      for (const g of S.mesh.neighbours[f]) {
        if (seen.has(g)) continue;
        const dot = n[3 * f] * n[3 * g] + n[3 * f + 1] * n[3 * g + 1] + n[3 * f + 2] * n[3 * g + 2];
        if (Math.abs(dot) >= limit) { seen.add(g); stack.push(g); }   // |dot|: a shell's normals may flip
      }
    }
    return seen;
  }
  function select(ev, dragging) {
    const h = pick(ev);
    if (!h) return;
    const m = mode();
    if (m !== "sphere") S.sphere = null;
    if (m === "faces" && !dragging) {
      if (S.selected.has(h.face)) S.selected.delete(h.face); else S.selected.add(h.face);
    } else if (m === "paint") {
      facesWithin(h.point, Number($("brush").value) || 0, false).forEach((f) => S.selected.add(f));
      S.selected.add(h.face);
    } else if (m === "grow" && !dragging) {
      grow(h.face).forEach((f) => S.selected.add(f));
    } else if (m === "sphere" && !dragging) {
      const radius = Number($("radius").value) || 0;
      S.sphere = { center: [h.point.x, h.point.y, h.point.z], radius: radius };
      S.selected = new Set(facesWithin(h.point, radius, true));
    }
    paint();
  }

  SFKit.orbit(canvas, camera, view, render, {
    press: (ev) => { if (mode() !== "paint") return false; select(ev, true); return true; },
    move: (ev) => select(ev, true),
    click: (ev) => select(ev, false),
  });
  $("clear").addEventListener("click", () => { S.selected.clear(); S.sphere = null; S.active = null; paint(); });

  // ---------------------------------------------------------------- selectors
  function round(x) { return Number(x.toPrecision(7)); }
  function selector() {
    if (S.sphere) return { sphere: { center: S.sphere.center.map(round), radius: round(S.sphere.radius) } };
    if (!S.selected.size) return null;
    const ids = Array.from(S.selected).sort((a, b) => a - b);
    // a solid's faces are those of its tetrahedral mesh, unknown here: its picks go as a box
    if ($("as-box").checked || S.doc.geometry.kind === "solid") {
      const lo = [Infinity, Infinity, Infinity], hi = [-Infinity, -Infinity, -Infinity];
      const P = S.mesh.P, F = S.mesh.F, pad = 1e-4 * S.mesh.diag;
      ids.forEach((f) => { for (let i = 0; i < 3; i++) { const v = F[3 * f + i];
        for (let a = 0; a < 3; a++) { lo[a] = Math.min(lo[a], P[3 * v + a]); hi[a] = Math.max(hi[a], P[3 * v + a]); } } });
      return { box: { min: lo.map((x) => round(x - pad)), max: hi.map((x) => round(x + pad)) } };
    }
    if (S.mesh.faceGroups) {                     // the selection is one whole group: name it
      const g = S.mesh.faceGroups[ids[0]];
      let count = 0;
      for (let f = 0; f < S.mesh.nf; f++) if (S.mesh.faceGroups[f] === g) count++;
      if (count === ids.length && ids.every((f) => S.mesh.faceGroups[f] === g) && S.mesh.groups[g]) {
        return { group: S.mesh.groups[g] };
      }
    }
    return { faces: ids };
  }
  function selectorText(sel) {
    if (typeof sel === "string") return sel;
    const k = Object.keys(sel)[0];
    if (k === "faces") return "faces (" + sel.faces.length + ")";
    return k + " " + JSON.stringify(sel[k]);
  }
  function addItem(table, item) {
    const ids = Array.from(S.selected);
    S.doc[table] = S.doc[table] || [];
    S.doc[table].push(item);
    S.selections[table].push(ids);
    S.selected.clear(); S.sphere = null;
    renderItems(); paint();
  }
  $("add-support").addEventListener("click", () => {
    const sel = selector();
    if (!sel) { status("select faces on the model first", true); return; }
    const fix = Array.from(document.querySelectorAll("#fix input:checked")).map((i) => i.value);
    const all6 = fix.length === 6, pin = fix.length === 3 && ["x", "y", "z"].every((d) => fix.includes(d));
    addItem("supports", { name: uniqueName("supports", $("support-name").value || "support"), select: sel,
                          fix: all6 ? "all" : pin ? "pin" : fix });
  });
  $("add-load").addEventListener("click", () => {
    const sel = selector();
    if (!sel) { status("select faces on the model first", true); return; }
    const kind = $("load-kind").value;
    const vec = [Number($("load-x").value), Number($("load-y").value), Number($("load-z").value)];
    const item = { name: uniqueName("loads", $("load-name").value || "load"), select: sel };
    item[kind] = kind === "pressure" ? vec[0] : vec;
    if ($("load-case").value) item.case = $("load-case").value;
    addItem("loads", item);
  });
  function uniqueName(table, base) {
    const names = new Set((S.doc[table] || []).map((x) => x.name));
    let name = base, k = 2;
    while (names.has(name)) name = base + "-" + k++;
    return name;
  }
  function renderItems() {
    ["supports", "loads"].forEach((table) => {
      const ul = $(table);
      ul.textContent = "";
      (S.doc[table] || []).forEach((item, i) => {
        const li = el("li", { "data-key": table + "[" + i + "]" });
        const what = table === "supports" ? "fix " + JSON.stringify(item.fix)
          : ["force", "pressure", "traction", "gravity"].filter((k) => k in item).map((k) => k + " " + JSON.stringify(item[k])).join("");
        li.appendChild(el("span", {}, (item.name || table) + ": " + selectorText(item.select) + ", " + what
                                         + (item.case ? " (case " + item.case + ")" : "")));
        const show = el("button", { type: "button", "class": "show" }, "show");
        show.addEventListener("click", () => { S.active = { table: table, index: i }; paint(); });
        const del = el("button", { type: "button", "class": "delete" }, "delete");
        del.addEventListener("click", () => {
          S.doc[table].splice(i, 1); S.selections[table].splice(i, 1); S.active = null; renderItems(); paint();
        });
        li.appendChild(show); li.appendChild(del);
        ul.appendChild(li);
      });
    });
    showErrors();
  }

  // ---------------------------------------------------------------- form (geometry, material, method)
  function fieldRow(key, label, input) {
    const row = el("div", { "class": "field", "data-key": key });
    row.appendChild(el("label", {}, label));
    row.appendChild(input);
    return row;
  }
  function bind(input, get, set) {
    input.value = get() === undefined || get() === null ? "" : String(get());
    input.addEventListener("change", () => set(input.value));
  }
  function number(v) { return v === "" ? undefined : (isNaN(Number(v)) ? v : Number(v)); }
  function select_(options, value) {
    const s = el("select");
    options.forEach((o) => s.appendChild(el("option", { value: o }, o === "" ? "(default)" : o)));
    s.value = value === undefined || value === null ? "" : String(value);
    return s;
  }
  function optionInput(name, prop, opt) {
    const vals = (prop.enum || (prop.anyOf || []).flatMap((a) => a.enum || (a.const !== undefined ? [a.const] : [])));
    const types = [prop.type].concat((prop.anyOf || []).map((a) => a.type)).filter(Boolean);
    let input;
    if (vals.length) input = select_([""].concat(vals.map(String)), opt[name]);
    else if (types.includes("boolean")) input = select_(["", "true", "false"], opt[name]);
    else input = el("input", { type: "text", placeholder: prop.default === undefined || prop.default === null ? "" : String(prop.default) });
    if (input.tagName === "INPUT") input.value = opt[name] === undefined ? "" : String(opt[name]);
    input.addEventListener("change", () => {
      const v = input.value;
      if (v === "") delete opt[name];
      else if (v === "true" || v === "false") opt[name] = v === "true";
      else opt[name] = types.includes("string") && !types.includes("number") ? v : number(v);
    });
    if (prop.description) input.title = prop.description;
    return input;
  }
  function renderForm() {
    const form = $("form");
    form.textContent = "";
    const g = S.doc.geometry, mat = (S.doc.material = S.doc.material || {});
    const kind = select_(["shell", "solid"], g.kind);
    kind.addEventListener("change", () => { g.kind = kind.value; if (kind.value === "solid") delete g.thickness; renderForm(); });
    form.appendChild(fieldRow("geometry.kind", "kind", kind));
    const units = select_(["mm", "cm", "m", "in"], g.units);
    units.addEventListener("change", () => { g.units = units.value; });
    form.appendChild(fieldRow("geometry.units", "units", units));
    if (g.kind === "shell") {
      const t = el("input", { type: "text" });
      bind(t, () => g.thickness, (v) => { g.thickness = number(v); });
      form.appendChild(fieldRow("geometry.thickness", "wall thickness [" + g.units + "]", t));
    }
    const preset = select_([""].concat(S.materials), mat.preset);
    preset.addEventListener("change", () => { if (preset.value) mat.preset = preset.value; else delete mat.preset; });
    form.appendChild(fieldRow("material.preset", "material", preset));
    const methods = [""].concat(Object.keys(S.methods));
    const opt = S.doc.optimize || {};
    const method = select_(methods, opt.method);
    method.addEventListener("change", () => {
      if (method.value) S.doc.optimize = { method: method.value }; else delete S.doc.optimize;
      renderForm();
    });
    form.appendChild(fieldRow("optimize.method", "method (none: analysis)", method));
    const schema = S.methods[opt.method];
    if (schema) {
      Object.keys(schema.properties || {}).forEach((name) => {
        const prop = schema.properties[name];
        if (name === "method" || prop.$ref || (prop.anyOf || []).some((a) => a.$ref)) return;
        form.appendChild(fieldRow("optimize." + name, name, optionInput(name, prop, opt)));
      });
    }
    showErrors();
  }
  function showErrors() {
    document.querySelectorAll("[data-key] > .error").forEach((e) => e.remove());
    const general = [];
    S.errors.forEach((err) => {
      let target = null;
      if (err.key) {
        const parts = err.key.split(".");
        for (let n = parts.length; n > 0 && !target; n--) {
          target = document.querySelector('[data-key="' + parts.slice(0, n).join(".") + '"]');
        }
      }
      if (target) target.appendChild(el("span", { "class": "error" }, err.message));
      else general.push(err.message);
    });
    $("errors").textContent = general.join("\n");
  }

  // ---------------------------------------------------------------- open, check, run
  function opened(r) {
    if (!r.ok) { status(r.error || "could not open", true); return; }
    S.doc = r.doc; S.project = r.project; S.selections = r.selections; S.selected.clear(); S.sphere = null;
    S.active = null; S.errors = [];
    loadMesh(r.mesh);
    renderForm(); renderItems();
    $("result").hidden = true; $("report-view").hidden = true;
    status("project " + r.project + ": " + r.mesh.faces + " faces (" + r.problem + ")"
           + (r.last_run ? "; its last run's results are below" : ""));
    if (r.last_run) showResult(r.last_run);
    document.body.dataset.project = r.project;
  }
  async function refreshLists() {
    const ex = await api("/api/examples");
    S.methods = ex.methods || {}; S.materials = ex.materials || [];
    $("example").textContent = "";
    (ex.examples || []).forEach((e) => $("example").appendChild(el("option", { value: e.name },
      e.name + " (" + e.kind + (e.method ? ", " + e.method : "") + ")")));
    const ms = await api("/api/meshes");
    $("mesh").textContent = "";
    (ms.meshes || []).forEach((m) => $("mesh").appendChild(el("option", { value: m }, m)));
  }
  $("open-example").addEventListener("click", async () => opened(await api("/api/open", { example: $("example").value })));
  $("open-mesh").addEventListener("click", async () => opened(await api("/api/open", { mesh: $("mesh").value })));
  $("upload").addEventListener("change", async () => {
    const file = $("upload").files[0];
    if (!file) return;
    const r = await fetch("/api/upload?name=" + encodeURIComponent(file.name), { method: "POST", body: file });
    const data = await r.json();
    if (!data.ok) { status(data.error, true); return; }
    await refreshLists();
    opened(await api("/api/open", { mesh: data.mesh }));
  });
  async function check(path) {
    const r = await api(path, { project: S.project, doc: S.doc });
    S.errors = r.errors || (r.ok ? [] : [{ key: "", message: r.error }]);
    showErrors();
    if (r.ok) status(path === "/api/validate" ? "the problem is valid" : "saved " + (r.problem || ""));
    return r;
  }
  $("validate").addEventListener("click", () => check("/api/validate"));
  $("save").addEventListener("click", () => check("/api/save"));
  $("run").addEventListener("click", async () => {
    const r = await check("/api/run");
    if (!r.ok) return;
    S.job = r.job.id;
    document.body.dataset.job = "running";
    $("log").textContent = ""; $("cancel").disabled = false; $("run").disabled = true;
    $("result").hidden = true; $("report-view").hidden = true;
    const src = new EventSource("/api/jobs/" + r.job.id + "/events");
    src.addEventListener("line", (ev) => { $("log").textContent += JSON.parse(ev.data) + "\n"; $("log").scrollTop = 1e9; });
    src.addEventListener("state", async (ev) => { src.close(); finished(JSON.parse(ev.data)); });
  });
  $("cancel").addEventListener("click", async () => { if (S.job) await api("/api/jobs/" + S.job + "/cancel", {}); });
  async function finished(state) {
    $("cancel").disabled = true; $("run").disabled = false;
    const job = await api("/api/jobs/" + S.job);
    document.body.dataset.job = state;
    status("run " + state + (job.returncode !== null ? " (exit " + job.returncode + ")" : ""), state !== "done");
    if (state === "done") showResult(job);
  }
  function showResult(job) {
    const v = job.verdict || {};
    $("verdict").textContent = "verdict: " + (v.status || "none").toUpperCase();
    $("verdict").className = v.status || "";
    document.body.dataset.verdict = v.status || "none";
    const link = (id, path) => { const a = $(id); a.hidden = !path; if (path) a.href = "/files/" + path + "?download=1"; };
    link("dl-stl", job.outputs.mesh); link("dl-3mf", job.outputs.mesh_3mf);
    link("dl-problem", "projects/" + S.project + "/problem.toml");
    if (job.outputs.report) {
      $("open-report").href = "/files/" + job.outputs.report;
      $("report").src = "/files/" + job.outputs.report;
      $("report-view").hidden = false;
    }
    $("result").hidden = false;
  }

  // hooks for tests: where a model point is on the page, the set-up as posted
  window.stressformApp = {
    screenOf: function (x, y, z) {
      const p = new THREE.Vector3(x, y, z).project(camera), r = canvas.getBoundingClientRect();
      return { x: r.left + (p.x + 1) / 2 * r.width, y: r.top + (1 - p.y) / 2 * r.height };
    },
    doc: () => S.doc, rotate: (d) => { view.az += d; render(); },
  };
  refreshLists().then(() => { document.body.dataset.ready = "true"; render(); });
})();
