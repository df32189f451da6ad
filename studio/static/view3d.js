// relief studio: the 3D view of a mesh (or of a height, as its relief), with three.js 0.171.0
// vendored in ./three/ (see three/README.md). A module: loaded from /m/TOKEN/, so that its
// imports carry the session's token. It uses app.js's globals (state, $, TOKEN, setBusy,
// paneError, hooks) and sets window.relief3d for app.js.
//
// GET /api/mesh answers a GLB (metres, +y up, as the project's GLB writer writes it); its
// headers give the triangles, the watertight state, the STL size and whether it is a display
// copy (then the exact solid is asked for next). The camera is kept across changes.
import * as THREE from "./three/three.module.min.js";
import { OrbitControls } from "./three/OrbitControls.js";

const canvas = $("canvas3d");
let renderer = null;  // made on the first show (a page without WebGL still works in 2D)

function softwareGL() {
  // WebGL drawn by the CPU (SwiftShader, llvmpipe): multisampling there costs more than the
  // frame itself, so it is left out
  try {
    const gl = document.createElement("canvas").getContext("webgl2");
    const ext = gl && gl.getExtension("WEBGL_debug_renderer_info");
    const name = ext ? String(gl.getParameter(ext.UNMASKED_RENDERER_WEBGL)) : "";
    const lose = gl && gl.getExtension("WEBGL_lose_context");
    if (lose) lose.loseContext();
    return /swiftshader|llvmpipe|software/i.test(name);
  } catch (e) { return false; }
}

function webgl() {
  if (!renderer) {
    const soft = softwareGL();
    renderer = new THREE.WebGLRenderer({ canvas, antialias: !soft });
    renderer.setPixelRatio(Math.min(2, window.devicePixelRatio || 1));
    canvas.dataset.software = soft ? "1" : "0";
  }
  return renderer;
}

function snapshot() {
  // the view as a picture (Hold): drawn and read in one go, the drawing buffer is not kept
  render();
  return canvas.toDataURL("image/png");
}
const scene = new THREE.Scene();
scene.background = new THREE.Color(0x111111);
const camera = new THREE.PerspectiveCamera(35, 1, 0.0005, 50);
const controls = new OrbitControls(camera, canvas);
controls.enableDamping = false;
scene.add(new THREE.HemisphereLight(0xffffff, 0x303038, 0.55));
const sun = new THREE.DirectionalLight(0xffffff, 2.2);
scene.add(sun, sun.target);
// matte (Lambert), as the 2D shading: a relief is judged by its diffuse light, and in WebGL drawn
// by the CPU a physically based material costs about 2.5 times as much a pixel
const material = new THREE.MeshLambertMaterial({ color: 0xd9d2c3, flatShading: true });
let mesh = null, grid = null, box = null, shownKey = null, fitted = false, center = new THREE.Vector3();
let request = null;  // the AbortController of the request in flight

function parseGlb(buf) {
  // the GLB writer's layout: one mesh, POSITION float32 VEC3 (accessor 0), uint32 indices (1)
  const dv = new DataView(buf);
  if (dv.getUint32(0, true) !== 0x46546C67) throw new Error("not a GLB");
  const jsonLen = dv.getUint32(12, true);
  const doc = JSON.parse(new TextDecoder().decode(new Uint8Array(buf, 20, jsonLen)));
  const binStart = 20 + jsonLen + 8;
  const acc = doc.accessors, views = doc.bufferViews;
  const prim = doc.meshes[0].primitives[0];
  const pa = acc[prim.attributes.POSITION], pv = views[pa.bufferView];
  const ia = acc[prim.indices], iv = views[ia.bufferView];
  const pos = new Float32Array(buf, binStart + (pv.byteOffset || 0), pa.count * 3);
  const idx = new Uint32Array(buf, binStart + (iv.byteOffset || 0), ia.count);
  return { pos, idx };
}

function niceStep(v) {
  const e = Math.pow(10, Math.floor(Math.log10(v)));
  return [1, 2, 5, 10].map((m) => m * e).find((x) => x >= v);
}

function resize() {
  if (!renderer) return false;
  const w = canvas.clientWidth, h = canvas.clientHeight;
  if (!w || !h) return false;
  if (canvas.width !== Math.round(w * renderer.getPixelRatio()) ||
      canvas.height !== Math.round(h * renderer.getPixelRatio())) {
    renderer.setSize(w, h, false);
    camera.aspect = w / h; camera.updateProjectionMatrix();
  }
  return true;
}

function render() {
  if (!resize()) return;
  renderer.render(scene, camera);
  canvas.dataset.renders = String(+(canvas.dataset.renders || 0) + 1);
}

function light() {
  // the light of the page's sliders: azimuth clockwise from +x seen from above (as the 2D
  // shading's), elevation above the plate
  const az = +$("azimuth").value * Math.PI / 180, el = +$("elevation").value * Math.PI / 180;
  const r = 1;
  sun.position.set(center.x + r * Math.cos(el) * Math.cos(az), center.y + r * Math.sin(el),
                   center.z + r * Math.cos(el) * Math.sin(az));
  sun.target.position.copy(center);
  render();
}

function shading() {
  const smooth = $("shading").value === "smooth";
  if (mesh && smooth && !mesh.geometry.getAttribute("normal")) mesh.geometry.computeVertexNormals();
  material.flatShading = !smooth;
  material.needsUpdate = true;
  render();
}

function fit() {
  if (!mesh) return;
  const b = new THREE.Box3().setFromObject(mesh);
  const size = b.getSize(new THREE.Vector3()), c = b.getCenter(new THREE.Vector3());
  const r = Math.max(size.x, size.y, size.z) || 0.01;
  controls.target.copy(c);
  camera.position.set(c.x + 0.15 * r, c.y + 1.25 * r, c.z + 1.35 * r);
  camera.near = r / 200; camera.far = r * 40; camera.updateProjectionMatrix();
  controls.update();
  render();
}

function place(pos, idx, facts) {
  const geo = new THREE.BufferGeometry();
  geo.setAttribute("position", new THREE.BufferAttribute(pos, 3));
  geo.setIndex(new THREE.BufferAttribute(idx, 1));
  geo.computeBoundingBox();
  if (mesh) { scene.remove(mesh); mesh.geometry.dispose(); }
  mesh = new THREE.Mesh(geo, material);
  scene.add(mesh);
  if ($("shading").value === "smooth") geo.computeVertexNormals();
  const b = geo.boundingBox, size = b.getSize(new THREE.Vector3());
  b.getCenter(center);
  // a grid in mm on the plate's bottom (y = 0), a cell a nice step of about a tenth of the
  // solid's width, and the bounding box
  const mm = Math.max(size.x, size.z) * 1000;
  const cell = niceStep(mm / 10);
  const cells = Math.ceil(1.6 * mm / cell / 2) * 2;
  if (grid) { scene.remove(grid); grid.geometry.dispose(); }
  grid = new THREE.GridHelper(cells * cell / 1000, cells, 0x5b6270, 0x33363d);
  grid.position.set(center.x, b.min.y - 1e-5, center.z);
  scene.add(grid);
  if (box) scene.remove(box);
  box = new THREE.Box3Helper(b.clone(), 0xffd24a);
  scene.add(box);
  const ext = [size.x, -size.z, size.y].map((m) => Math.abs(m * 1000));
  const water = facts.watertight === "yes";
  const info = $("info3d");
  info.textContent = "";
  const line = (text, cls) => { const d = document.createElement("div"); d.textContent = text; if (cls) d.className = cls; info.appendChild(d); };
  line(`${facts.node} · ${ext.map((x) => x.toFixed(1)).join(" × ")} mm (x × y × z)`);
  line(`${Number(facts.triangles).toLocaleString("en")} triangles · STL ${(facts.stl / 1e6).toFixed(2)} MB`);
  line(water ? "watertight" : `not watertight: ${facts.watertight.replace(/^no: /, "")}`, water ? "" : "bad");
  line(`grid: ${+cell.toPrecision(3)} mm cells`);
  if (facts.display) line(`display: ${facts.display} (the exact solid follows)`, "display");
  canvas.dataset.triangles = facts.triangles;
  canvas.dataset.watertight = facts.watertight;
  canvas.dataset.exact = facts.display ? "0" : "1";
  canvas.dataset.display = facts.display || "";
  canvas.dataset.node = facts.node;
  if (!fitted) { fitted = true; fit(); }
  light();
}

async function fetchMesh(node, port, after, exact, ctl) {
  const q = new URLSearchParams({ node, after, token: TOKEN });
  if (port) q.set("port", port);
  if (exact) q.set("exact", "1");
  const resp = await fetch(`/api/mesh?${q}`, { signal: ctl.signal });
  if (!resp.ok) {
    let msg = `${resp.status}`;
    try { msg = (await resp.json()).error; } catch (e) { /* keep the status */ }
    throw new Error(msg);
  }
  const buf = await resp.arrayBuffer();
  const h = (k) => resp.headers.get(k);
  return { buf, facts: { node, change: +h("X-Relief-Change"), triangles: +h("X-Relief-Triangles"),
                         watertight: h("X-Relief-Watertight") || "", stl: +h("X-Relief-STL-Bytes"),
                         display: h("X-Relief-Display") } };
}

async function show(node, port, after) {
  if (request) request.abort();
  const ctl = new AbortController();
  request = ctl;
  const key = `${node}|${port}`;
  if (shownKey !== key) fitted = false;  // another object: framed anew; the same: camera kept
  $("preview-title").textContent = node;
  setBusy(true);
  try {
    try { webgl(); } catch (e) {
      throw new Error(`the 3D view needs WebGL, which this browser does not give (${e.message}); the 2D view works`);
    }
    let got = await fetchMesh(node, port, after, false, ctl);
    for (;;) {
      if (request !== ctl) return;
      // the exact solid is asked for before the copy is drawn: it comes as soon as the
      // server has it, and its bytes arrive while the copy is drawn (the copy's answer set it
      // computing already)
      const next = got.facts.display ? fetchMesh(node, port, after, true, ctl) : null;
      if (next) next.catch(() => {});  // a failure is met where it is awaited
      const t0 = performance.now();
      const { pos, idx } = parseGlb(got.buf);
      place(pos, idx, got.facts);
      canvas.dataset.drawMs = (performance.now() - t0).toFixed(1);  // parse, build, render
      shownKey = key;
      paneError(null);
      canvas.dataset.change = got.facts.change;
      $("preview-state").textContent = `change ${got.facts.change}` + (got.facts.display ? " (display copy)" : "");
      // the time the new mesh reached the screen (read by the tests and bench/bench_studio.py)
      const exact = !got.facts.display;
      requestAnimationFrame(() => {
        canvas.dataset.paintedAt = performance.now().toFixed(1);
        if (exact) canvas.dataset.exactAt = canvas.dataset.paintedAt;
      });
      if (!next) break;
      got = await next;
    }
    if (request === ctl) { setBusy(false); request = null; }
  } catch (e) {
    if (e.name === "AbortError") return;
    if (request === ctl) { setBusy(false); request = null; }
    $("preview-state").textContent = "";
    paneError(e.message);
  }
}

controls.addEventListener("change", render);
new ResizeObserver(() => render()).observe(canvas);

window.relief3d = { show, light, shading, fit, render, snapshot, version: THREE.REVISION };
document.dispatchEvent(new Event("relief3d"));
