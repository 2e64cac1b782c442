// stressform report viewer: draws the scene of <script id="stressform-scene"> with three.js (the
// vendored build inlined before this code defines THREE). It reads the page only and fetches
// nothing. Layers (surfaces, member lines) coloured by a field of the active load case, the
// deformed shape by a scale slider, supports (dark squares) and loads (red arrows) of the case.
// Hooks for tests: #sf-viewer[data-state] = "ready" | "no-webgl" | "error", [data-case], and
// window.stressformView = {setCase, setDeform, rotate, layers}.
(function () {
  "use strict";
  const root = document.getElementById("sf-viewer");
  const sceneEl = document.getElementById("stressform-scene");
  if (!root || !sceneEl) return;
  const S = JSON.parse(sceneEl.textContent);

  const decode = SFKit.decode, el = SFKit.el;
  function fmt(v) {
    if (!isFinite(v)) return "\u2013";
    if (v === 0) return "0";
    const a = Math.abs(v);
    return (a >= 1e-3 && a < 1e5) ? String(Number(v.toPrecision(4))) : v.toExponential(2);
  }
  // sRGB (0..255) colour maps to the renderer's linear working space
  function toLinear(c) { c /= 255; return c <= 0.04045 ? c / 12.92 : Math.pow((c + 0.055) / 1.055, 2.4); }
  const LUT = {};
  for (const name in S.cmaps) LUT[name] = Float32Array.from(S.cmaps[name], toLinear);

  const canvas = root.querySelector("canvas.sf-canvas");
  let stage;
  try {
    stage = SFKit.stage(canvas);
  } catch (err) {
    root.dataset.state = "no-webgl";
    root.querySelector(".sf-status").textContent =
      "WebGL is not available in this browser: the pictures below show the part.";
    return;
  }
  root.dataset.state = "loading";
  const renderer = stage.renderer, scene = stage.scene, camera = stage.camera;

  // ---------------------------------------------------------------- layers
  const box = new THREE.Box3();
  const layers = S.layers.map(function (L) {
    const P = decode(L.V, Float32Array);
    const n = P.length / 3;
    for (let i = 0; i < n; i++) box.expandByPoint(new THREE.Vector3(P[3 * i], P[3 * i + 1], P[3 * i + 2]));
    const idx = decode(L.kind === "surface" ? L.F : L.E, Uint32Array);
    const per = L.kind === "surface" ? 3 : 2;           // corners per element
    const count = idx.length;                            // drawn vertices (non-indexed)
    const base = new Float32Array(3 * count);
    for (let k = 0; k < count; k++) {
      const v = idx[k];
      base[3 * k] = P[3 * v]; base[3 * k + 1] = P[3 * v + 1]; base[3 * k + 2] = P[3 * v + 2];
    }
    const geom = new THREE.BufferGeometry();
    const pos = new THREE.BufferAttribute(base.slice(), 3);
    const col = new THREE.BufferAttribute(new Float32Array(3 * count).fill(0.7), 3);
    geom.setAttribute("position", pos);
    geom.setAttribute("color", col);
    let obj;
    if (L.kind === "surface") {
      geom.computeVertexNormals();
      const mat = new THREE.MeshLambertMaterial({ vertexColors: true, side: THREE.DoubleSide,
        transparent: L.opacity < 1, opacity: L.opacity, polygonOffset: true, polygonOffsetFactor: 1,
        polygonOffsetUnits: 1 });
      obj = new THREE.Mesh(geom, mat);
    } else {
      obj = new THREE.LineSegments(geom, new THREE.LineBasicMaterial({ vertexColors: true }));
    }
    obj.visible = !!L.visible;
    scene.add(obj);
    return { spec: L, idx: idx, per: per, count: count, base: base, geom: geom, obj: obj, field: 0,
             cache: {}, dispCache: {} };
  });
  if (box.isEmpty()) box.set(new THREE.Vector3(-1, -1, -1), new THREE.Vector3(1, 1, 1));
  const center = box.getCenter(new THREE.Vector3());
  const diag = Math.max(box.getSize(new THREE.Vector3()).length(), 1e-9);
  camera.near = diag * 1e-3; camera.far = diag * 100; camera.updateProjectionMatrix();

  function fieldValues(layer, f, c) {
    const key = f + "/" + c;
    if (!(key in layer.cache)) {
      const F = layer.spec.fields[f];
      const b64 = F.values[c] || F.values.all;
      layer.cache[key] = b64 ? decode(b64, Float32Array) : null;
    }
    return layer.cache[key];
  }
  function displacement(layer, c) {
    const D = layer.spec.displacement;
    if (!D || !D[c]) return null;
    if (!(c in layer.dispCache)) layer.dispCache[c] = decode(D[c], Float32Array);
    return layer.dispCache[c];
  }

  // ---------------------------------------------------------------- markers
  const markerGroup = new THREE.Group();
  scene.add(markerGroup);
  const arrowLength = 0.08 * diag;
  function buildMarkers(c) {
    while (markerGroup.children.length) markerGroup.remove(markerGroup.children[0]);
    S.markers.forEach(function (m) {
      const P = m.P;
      if (m.kind === "load") {
        if (c !== "envelope" && m.case && m.case !== c) return;
        for (let i = 0; i < P.length / 3; i++) {
          const d = new THREE.Vector3(m.D[3 * i], m.D[3 * i + 1], m.D[3 * i + 2]);
          const tip = new THREE.Vector3(P[3 * i], P[3 * i + 1], P[3 * i + 2]);
          const origin = tip.clone().addScaledVector(d, -arrowLength);
          markerGroup.add(new THREE.ArrowHelper(d, origin, arrowLength, 0xd62728, 0.3 * arrowLength,
                                                0.15 * arrowLength));
        }
      } else {
        const g = new THREE.BufferGeometry();
        g.setAttribute("position", new THREE.BufferAttribute(Float32Array.from(P), 3));
        const support = m.kind === "support";
        markerGroup.add(new THREE.Points(g, new THREE.PointsMaterial({
          color: support ? 0x1d2430 : 0xff0000, size: support ? 7 : 14, sizeAttenuation: false,
          depthTest: support })));
      }
    });
  }

  // ---------------------------------------------------------------- state and drawing
  const HOME = { az: -60, el: 30, dist: 1.7 * diag };     // three-quarter view, the part filling the frame
  const state = { c: S.cases[0], deform: 0, az: HOME.az, el: HOME.el, dist: HOME.dist, target: center.clone() };
  let maxDisp = 0;
  layers.forEach(function (l) { maxDisp = Math.max(maxDisp, l.spec.max_displacement || 0); });
  const autoScale = maxDisp > 0 ? 0.1 * diag / maxDisp : 0;    // deformation x1 on the slider: 10% of the part

  function paint(layer) {
    const spec = layer.spec;
    const colours = layer.geom.getAttribute("color");
    const arr = colours.array;
    const F = spec.fields[layer.field];
    const vals = F ? fieldValues(layer, layer.field, state.c) : null;
    if (!vals) { arr.fill(0.62); colours.needsUpdate = true; return; }
    const lut = LUT[F.cmap] || LUT.viridis;
    const nl = lut.length / 3;
    const lo = F.min, span = (F.max - F.min) || 1;
    for (let k = 0; k < layer.count; k++) {
      const e = (k / layer.per) | 0;
      const v = F.per === "vertex" ? vals[layer.idx[k]] : vals[e];
      let t = (v - lo) / span;
      t = isFinite(t) ? Math.min(Math.max(t, 0), 1) : 0;
      const j = Math.min(nl - 1, Math.round(t * (nl - 1)));
      arr[3 * k] = lut[3 * j]; arr[3 * k + 1] = lut[3 * j + 1]; arr[3 * k + 2] = lut[3 * j + 2];
    }
    colours.needsUpdate = true;
  }
  function deform(layer) {
    const pos = layer.geom.getAttribute("position");
    const arr = pos.array;
    const D = displacement(layer, state.c);
    const s = D ? state.deform * autoScale : 0;
    for (let k = 0; k < layer.count; k++) {
      const v = layer.idx[k];
      for (let a = 0; a < 3; a++) arr[3 * k + a] = layer.base[3 * k + a] + (s ? s * D[3 * v + a] : 0);
    }
    pos.needsUpdate = true;
    if (layer.spec.kind === "surface") layer.geom.computeVertexNormals();
    layer.geom.computeBoundingSphere();
  }

  let pending = false;
  function render() {
    if (pending) return;
    pending = true;
    requestAnimationFrame(function () {
      pending = false;
      const w = canvas.clientWidth || 800, h = canvas.clientHeight || 560;
      if (canvas.width !== Math.round(w * renderer.getPixelRatio())) renderer.setSize(w, h, false);
      SFKit.place(camera, state, w, h);
      renderer.render(scene, camera);
      root.dataset.frames = String(Number(root.dataset.frames || 0) + 1);
    });
  }

  // ---------------------------------------------------------------- controls
  const tabs = root.querySelector(".sf-tabs");
  const panel = root.querySelector(".sf-layers");
  const legend = root.querySelector(".sf-legend");
  const slider = root.querySelector("input.sf-deform");
  const sliderText = root.querySelector(".sf-deform-value");

  function drawLegend() {
    legend.textContent = "";
    layers.forEach(function (layer) {
      const F = layer.spec.fields[layer.field];
      if (!layer.obj.visible || !F) return;
      const item = el("div", { "class": "sf-legend-item" });
      item.appendChild(el("div", { "class": "sf-legend-title" },
                          layer.spec.name + ": " + F.name + (F.unit ? " [" + F.unit + "]" : "")));
      const bar = el("canvas", { width: "256", height: "14", "class": "sf-legend-bar" });
      const ctx = bar.getContext("2d");
      const lut = S.cmaps[F.cmap] || S.cmaps.viridis;
      const nl = lut.length / 3;
      for (let x = 0; x < 256; x++) {
        const j = Math.min(nl - 1, Math.round(x / 255 * (nl - 1)));
        ctx.fillStyle = "rgb(" + lut[3 * j] + "," + lut[3 * j + 1] + "," + lut[3 * j + 2] + ")";
        ctx.fillRect(x, 0, 1, 14);
      }
      item.appendChild(bar);
      const ticks = el("div", { "class": "sf-legend-ticks" });
      [F.min, 0.5 * (F.min + F.max), F.max].forEach(function (v, i) {
        ticks.appendChild(el("span", {}, (i === 2 && F.peak != null ? "\u2265 " : "") + fmt(v)));
      });
      item.appendChild(ticks);
      if (F.peak != null) {
        item.appendChild(el("div", { "class": "sf-legend-peak" }, "highest on this surface " + fmt(F.peak) +
                            (F.unit ? " " + F.unit : "") + " (range clipped: peaks at supports and point loads)"));
      }
      if (F.about) item.appendChild(el("div", { "class": "sf-legend-peak" }, F.about));
      legend.appendChild(item);
    });
  }
  function update() {
    root.dataset.case = state.c;
    tabs.querySelectorAll("button").forEach(function (b) {
      b.setAttribute("aria-selected", b.dataset.case === state.c ? "true" : "false");
    });
    layers.forEach(function (l) { paint(l); deform(l); });
    buildMarkers(state.c);
    const canDeform = autoScale > 0 && layers.some(function (l) { return displacement(l, state.c); });
    slider.disabled = !canDeform;
    sliderText.textContent = canDeform
      ? "displacements \u00d7 " + fmt(state.deform * autoScale)
      : (state.c === "envelope" ? "the envelope has no single deformed shape" : "no displacement field");
    drawLegend();
    render();
  }
  S.cases.forEach(function (c) {
    const b = el("button", { type: "button", role: "tab", "data-case": c }, c);
    b.addEventListener("click", function () { state.c = c; update(); });
    tabs.appendChild(b);
  });
  layers.forEach(function (layer, i) {
    const row = el("div", { "class": "sf-layer" });
    const id = "sf-layer-" + i;
    const box = el("input", { type: "checkbox", id: id, "data-layer": String(i) });
    box.checked = layer.obj.visible;
    box.addEventListener("change", function () { layer.obj.visible = box.checked; drawLegend(); render(); });
    row.appendChild(box);
    const note = layer.spec.decimated ? " (decimated: " + layer.spec.decimated.from + " \u2192 " +
      layer.spec.decimated.to + ")" : "";
    row.appendChild(el("label", { "for": id }, layer.spec.name + note));
    if (layer.spec.fields.length) {
      const sel = el("select", { "data-layer": String(i), "aria-label": "colour " + layer.spec.name + " by" });
      layer.spec.fields.forEach(function (F, j) {
        sel.appendChild(el("option", { value: String(j) }, F.name + (F.unit ? " [" + F.unit + "]" : "")));
      });
      sel.addEventListener("change", function () { layer.field = Number(sel.value); update(); });
      row.appendChild(sel);
    }
    panel.appendChild(row);
  });
  slider.addEventListener("input", function () { state.deform = Number(slider.value) / 10; update(); });
  root.querySelector("button.sf-reset").addEventListener("click", function () {
    state.az = HOME.az; state.el = HOME.el; state.dist = HOME.dist; state.target.copy(center); render();
  });

  SFKit.orbit(canvas, camera, state, render);

  window.stressformView = {
    setCase: function (c) { state.c = c; update(); },
    setDeform: function (k) { state.deform = k; slider.value = String(10 * k); update(); },
    rotate: function (dAz, dEl) { state.az += dAz; state.el += dEl || 0; render(); },
    layers: layers.map(function (l) { return l.spec.name; }),
  };
  try {
    update();
    root.dataset.state = "ready";
  } catch (err) {
    root.dataset.state = "error";
    root.querySelector(".sf-status").textContent = "The 3D view failed (" + err + "): the pictures below show the part.";
  }
})();
