// Pieces shared by the report's 3D view (viewer.js) and the serve app (web/static/app.js): base64
// arrays, DOM elements and a turntable camera (z up) about a target -- left-drag rotates, right- or
// shift-drag pans, the wheel zooms. Needs THREE (defined before it). Reads and fetches nothing.
const SFKit = (function () {
  "use strict";
  function decode(b64, Type) {
    const bin = atob(b64);
    const bytes = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
    return new Type(bytes.buffer);
  }
  function el(tag, attrs, text) {
    const e = document.createElement(tag);
    for (const k in attrs || {}) e.setAttribute(k, attrs[k]);
    if (text !== undefined) e.textContent = text;
    return e;
  }
  // renderer (white background, drawing buffer kept for screenshots), scene, z-up camera with a
  // headlight; throws where WebGL is missing
  function stage(canvas) {
    const renderer = new THREE.WebGLRenderer({ canvas: canvas, antialias: true, preserveDrawingBuffer: true });
    renderer.setPixelRatio(window.devicePixelRatio || 1);
    renderer.setClearColor(0xffffff, 1);
    const scene = new THREE.Scene();
    const camera = new THREE.PerspectiveCamera(35, 4 / 3, 1e-3, 1e3);
    camera.up.set(0, 0, 1);
    scene.add(camera);
    scene.add(new THREE.AmbientLight(0xffffff, 1.2));
    const headlight = new THREE.DirectionalLight(0xffffff, 2.0);
    headlight.position.set(0.3, 0.6, 1);
    camera.add(headlight);
    return { renderer: renderer, scene: scene, camera: camera };
  }
  // view: {az, el (degrees), dist, target: THREE.Vector3}
  function place(camera, view, width, height) {
    camera.aspect = width / height;
    camera.updateProjectionMatrix();
    const a = THREE.MathUtils.degToRad(view.az), e = THREE.MathUtils.degToRad(view.el);
    const dir = new THREE.Vector3(Math.cos(e) * Math.cos(a), Math.cos(e) * Math.sin(a), Math.sin(e));
    camera.position.copy(view.target).addScaledVector(dir, view.dist);
    camera.lookAt(view.target);
  }
  // hooks (optional): press(ev) -> true when the press is the page's own (e.g. painting; then
  // move(ev) gets the drag), click(ev) for a press released without moving.
  function orbit(canvas, camera, view, render, hooks) {
    hooks = hooks || {};
    let drag = null;
    canvas.addEventListener("pointerdown", function (ev) {
      drag = { x: ev.clientX, y: ev.clientY, x0: ev.clientX, y0: ev.clientY, pan: ev.button !== 0 || ev.shiftKey };
      drag.own = !drag.pan && hooks.press ? !!hooks.press(ev) : false;
      canvas.setPointerCapture(ev.pointerId);
    });
    canvas.addEventListener("pointermove", function (ev) {
      if (!drag) return;
      if (drag.own) { if (hooks.move) hooks.move(ev); return; }
      const dx = ev.clientX - drag.x, dy = ev.clientY - drag.y;
      drag.x = ev.clientX; drag.y = ev.clientY;
      if (drag.pan) {
        const k = view.dist * 0.0015;
        const right = new THREE.Vector3().setFromMatrixColumn(camera.matrixWorld, 0);
        const up = new THREE.Vector3().setFromMatrixColumn(camera.matrixWorld, 1);
        view.target.addScaledVector(right, -dx * k).addScaledVector(up, dy * k);
      } else {
        view.az -= dx * 0.4;
        view.el = Math.max(-89.9, Math.min(89.9, view.el + dy * 0.4));
      }
      render();
    });
    canvas.addEventListener("pointerup", function (ev) {
      const click = drag && !drag.own && !drag.pan && Math.hypot(ev.clientX - drag.x0, ev.clientY - drag.y0) < 4;
      drag = null;
      if (click && hooks.click) hooks.click(ev);
    });
    canvas.addEventListener("contextmenu", function (ev) { ev.preventDefault(); });
    canvas.addEventListener("wheel", function (ev) {
      ev.preventDefault();
      view.dist *= Math.exp(0.001 * ev.deltaY);
      render();
    }, { passive: false });
    window.addEventListener("resize", render);
  }
  return { decode: decode, el: el, stage: stage, place: place, orbit: orbit };
})();
