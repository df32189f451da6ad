// relief studio: measuring the picture and comparing two states. Plain JavaScript, loaded
// after app.js (whose state, $, api and hooks it uses).
//
// - the value under the cursor (a height in mm where a mesh node downstream gives the mapping,
//   else in pixel units; a normal's tilt and facing angles), from GET /api/values;
// - a profile along a drawn line (every pixel the line crosses, one sample each), a
//   histogram, a colour height map with its legend, a scale bar;
// - zoom (wheel), pan (drag; middle button, or left with no tool) and fit (double-click);
// - Hold: the preview shown now (2D or 3D) kept as A, compared with the live one (B) by a
//   split line, with both param sets listed.
"use strict";

const measure = {
  values: null,     // {node, port, change, w, h, c, raw, mm, pxmm, reader, type}
  loading: null,    // the key being fetched
  line: null,       // [[x0, y0], [x1, y1]]: the profile's line, in pixels of the picture
  colour: false,
  hist: false,
  zoom: 1, tx: 0, ty: 0,
  held: null,       // {view, params, change, node}
};

// -- the values of the shown picture -----------------------------------------------------------
function valuesKey(node, port, change) { return `${node}|${port}|${change}`; }

async function loadValues() {
  const img = $("preview");
  const node = img.dataset.node, port = img.dataset.port, change = +img.dataset.change;
  if (!node || !(state.shownType === "height" || state.shownType === "normals")) return null;
  const key = valuesKey(node, port, change);
  const v = measure.values;
  if (v && valuesKey(v.node, v.port, v.change) === key) return v;
  if (measure.loading && measure.loading.key === key) return measure.loading.promise;
  const promise = (async () => {
    const q = new URLSearchParams({ node, port, after: change, token: TOKEN });
    const resp = await fetch(`/api/values?${q}`);
    if (!resp.ok) return null;
    const buf = await resp.arrayBuffer();
    const [w, h] = resp.headers.get("X-Relief-Size").split(" ").map(Number);
    const type = resp.headers.get("X-Relief-Type");
    const c = type === "normals" ? 3 : 1;
    const raw = new Float32Array(buf, 0, w * h * c);
    const mmInfo = resp.headers.get("X-Relief-Mm");
    let mm = null, pxmm = null, reader = null;
    if (mmInfo) {
      const info = JSON.parse(mmInfo);
      mm = new Float32Array(buf, w * h * c * 4, w * h);
      pxmm = info.px_mm; reader = info.node;
    }
    const got = { node, port, change: +resp.headers.get("X-Relief-Change"), w, h, c, raw, mm,
                  pxmm, reader, type };
    if ($("preview").dataset.node === node) measure.values = got;
    return got;
  })();
  measure.loading = { key, promise };
  try { return await promise; } finally { if (measure.loading && measure.loading.key === key) measure.loading = null; }
}

function heightAt(v, x, y) {
  const i = y * v.w + x;
  return { raw: v.raw[i], mm: v.mm ? v.mm[i] : null };
}

function normalAt(v, x, y) {
  const i = 3 * (y * v.w + x);
  const nx = v.raw[i], ny = v.raw[i + 1], nz = v.raw[i + 2];
  const tilt = Math.acos(Math.max(-1, Math.min(1, nz))) * 180 / Math.PI;
  const facing = (Math.atan2(ny, nx) * 180 / Math.PI + 360) % 360;
  return { nx, ny, nz, tilt, facing };
}

function fmt(x, digits) { return Number.isFinite(x) ? (+x).toFixed(digits === undefined ? 3 : digits) : "–"; }

// -- the value under the cursor ----------------------------------------------------------------
function picturePixel(ev) {
  const r = $("preview").getBoundingClientRect();
  const [w, h] = pictureSize();
  if (!w || ev.clientX < r.left || ev.clientY < r.top || ev.clientX >= r.right || ev.clientY >= r.bottom) return null;
  return [Math.min(w - 1, Math.floor((ev.clientX - r.left) * w / r.width)),
          Math.min(h - 1, Math.floor((ev.clientY - r.top) * h / r.height))];
}

async function readout(ev) {
  const out = $("readout");
  if (state.view !== "2d") { setText(out, ""); return; }
  const px = picturePixel(ev);
  if (!px) { setText(out, ""); return; }
  const v = await loadValues();
  if (!v || v.w !== pictureSize()[0]) { out.textContent = `x ${px[0]}, y ${px[1]} px`; return; }
  const [x, y] = px;
  let text = `x ${x}, y ${y} px`;
  if (v.pxmm) text += ` (${fmt(x * v.pxmm, 2)}, ${fmt(y * v.pxmm, 2)} mm)`;
  if (v.type === "height") {
    const z = heightAt(v, x, y);
    text += `\nheight ${fmt(z.raw)} px units`;
    if (v.mm) text += Number.isFinite(z.mm) ? ` · ${fmt(z.mm)} mm (${v.reader})` : " · off the solid";
  } else {
    const n = normalAt(v, x, y);
    text += `\nnormal (${fmt(n.nx)}, ${fmt(n.ny)}, ${fmt(n.nz)}): tilt ${fmt(n.tilt, 1)}°, facing ${fmt(n.facing, 1)}°`;
  }
  out.textContent = text;
}
$("stage").addEventListener("pointermove", (ev) => { readout(ev); });
$("stage").addEventListener("pointerleave", () => { setText($("readout"), ""); });

// -- the profile ------------------------------------------------------------------------------
function linePixels(a, b) {
  // every pixel the line crosses, one sample each: max(|dx|, |dy|) + 1 of them
  const x0 = Math.round(a[0]), y0 = Math.round(a[1]), x1 = Math.round(b[0]), y1 = Math.round(b[1]);
  const n = Math.max(Math.abs(x1 - x0), Math.abs(y1 - y0)) + 1;
  const out = [];
  for (let i = 0; i < n; i++) {
    const t = n === 1 ? 0 : i / (n - 1);
    out.push([Math.round(x0 + t * (x1 - x0)), Math.round(y0 + t * (y1 - y0))]);
  }
  return out;
}

function clampPixel(p) {
  const [w, h] = pictureSize();
  return [Math.max(0, Math.min(w - 1, p[0])), Math.max(0, Math.min(h - 1, p[1]))];
}

let profileFrom = null;
overlay.addEventListener("pointerdown", (ev) => {
  if (!state.tool || state.tool.kind !== "profile") return;
  overlay.setPointerCapture(ev.pointerId);
  profileFrom = clampPixel(toPicture(ev));
  measure.line = [profileFrom, profileFrom];
  drawOverlay();
});
overlay.addEventListener("pointermove", (ev) => {
  if (!profileFrom) return;
  measure.line = [profileFrom, clampPixel(toPicture(ev))];
  drawOverlay();
});
overlay.addEventListener("pointerup", (ev) => {
  if (!profileFrom) return;
  measure.line = [profileFrom, clampPixel(toPicture(ev))];
  profileFrom = null;
  drawOverlay();
  plotProfile();
});

hooks.cleared.push((ctx, lw) => {
  // the profile's line stays drawn on its picture
  if (!measure.line || state.view !== "2d") return;
  const [a, b] = measure.line;
  ctx.strokeStyle = "#5ad1ff"; ctx.lineWidth = 1.5 * lw;
  ctx.beginPath(); ctx.moveTo(a[0] + 0.5, a[1] + 0.5); ctx.lineTo(b[0] + 0.5, b[1] + 0.5); ctx.stroke();
  ctx.fillStyle = "#5ad1ff";
  for (const p of [a, b]) { ctx.beginPath(); ctx.arc(p[0] + 0.5, p[1] + 0.5, 2.5 * lw, 0, 2 * Math.PI); ctx.fill(); }
});

function niceStep(span, count) {
  const raw = span / Math.max(1, count);
  const e = Math.pow(10, Math.floor(Math.log10(raw || 1)));
  return [1, 2, 2.5, 5, 10].map((m) => m * e).find((x) => x >= raw) || raw;
}

function axes(ctx, box, xr, yr, xlabel, ylabel) {
  // axes with ticks at nice steps; returns the mapping of data to canvas coordinates
  const [L, T, W, H] = box;
  const X = (x) => L + (x - xr[0]) / ((xr[1] - xr[0]) || 1) * W;
  const Y = (y) => T + H - (y - yr[0]) / ((yr[1] - yr[0]) || 1) * H;
  ctx.strokeStyle = "#777"; ctx.fillStyle = "#bbb"; ctx.lineWidth = 1; ctx.font = "11px sans-serif";
  ctx.beginPath(); ctx.moveTo(L, T); ctx.lineTo(L, T + H); ctx.lineTo(L + W, T + H); ctx.stroke();
  const xs = niceStep(xr[1] - xr[0], 6), ys = niceStep(yr[1] - yr[0], 4);
  ctx.textAlign = "center"; ctx.textBaseline = "top";
  for (let x = Math.ceil(xr[0] / xs) * xs; x <= xr[1] + 1e-9; x += xs) {
    ctx.beginPath(); ctx.moveTo(X(x), T + H); ctx.lineTo(X(x), T + H + 4); ctx.stroke();
    ctx.fillText(+x.toPrecision(4), X(x), T + H + 6);
  }
  ctx.textAlign = "right"; ctx.textBaseline = "middle";
  for (let y = Math.ceil(yr[0] / ys) * ys; y <= yr[1] + 1e-9; y += ys) {
    ctx.beginPath(); ctx.moveTo(L - 4, Y(y)); ctx.lineTo(L, Y(y)); ctx.stroke();
    ctx.fillText(+y.toPrecision(4), L - 6, Y(y));
  }
  ctx.textAlign = "center"; ctx.textBaseline = "bottom";
  ctx.fillText(xlabel, L + W / 2, T + H + 34);
  ctx.save(); ctx.translate(12, T + H / 2); ctx.rotate(-Math.PI / 2); ctx.textBaseline = "top";
  ctx.fillText(ylabel, 0, -8); ctx.restore();
  return [X, Y];
}

async function plotProfile() {
  const canvas = $("profile-plot");
  if (!measure.line) { setHidden(canvas, true); return; }
  const v = await loadValues();
  if (!v || v.type !== "height") { setHidden(canvas, true); return; }
  const pixels = linePixels(...measure.line);
  const raw = pixels.map(([x, y]) => v.raw[y * v.w + x]);
  const mm = v.mm ? pixels.map(([x, y]) => v.mm[y * v.w + x]) : null;
  const [a, b] = [pixels[0], pixels[pixels.length - 1]];
  const lengthPx = Math.hypot(b[0] - a[0], b[1] - a[1]);
  const unit = v.pxmm ? "mm" : "px";
  const along = pixels.map((p, i) => (pixels.length === 1 ? 0 : i / (pixels.length - 1)) * lengthPx * (v.pxmm || 1));
  const ys = mm || raw;
  const finite = ys.filter(Number.isFinite);
  window.reliefProfile = { node: v.node, port: v.port, change: v.change, from: a, to: b,
                           pixels, values: raw, mm, along, unit };
  setHidden(canvas, false);
  canvas.dataset.samples = pixels.length;
  canvas.dataset.change = v.change;
  const ctx = canvas.getContext("2d");
  ctx.clearRect(0, 0, canvas.width, canvas.height);
  let lo = finite.length ? Math.min(...finite) : 0, hi = finite.length ? Math.max(...finite) : 1;
  if (hi - lo < 1e-9) { lo -= 0.5; hi += 0.5; }
  const [X, Y] = axes(ctx, [56, 12, canvas.width - 72, canvas.height - 56], [0, along[along.length - 1] || 1],
    [lo, hi], `distance along the line (${unit}), ${pixels.length} samples`,
    mm ? `height (mm, ${v.reader})` : "height (px units)");
  ctx.strokeStyle = "#5ad1ff"; ctx.lineWidth = 1.5; ctx.beginPath();
  let pen = false;
  ys.forEach((y, i) => {
    if (!Number.isFinite(y)) { pen = false; return; }
    if (pen) ctx.lineTo(X(along[i]), Y(y)); else ctx.moveTo(X(along[i]), Y(y));
    pen = true;
  });
  ctx.stroke();
}

$("profile").addEventListener("click", () => {
  if (state.tool && state.tool.kind === "profile") { stopTool(); return; }
  stopTool();
  state.tool = { kind: "profile" };
  $("profile").classList.add("on");
  overlay.classList.remove("idle");
  $("tool-hint").textContent = "draw a line on the picture: its profile is plotted below";
});

// -- the histogram -----------------------------------------------------------------------------
async function plotHistogram() {
  const canvas = $("hist-plot");
  if (!measure.hist) { setHidden(canvas, true); return; }
  const v = await loadValues();
  if (!v) { setHidden(canvas, true); return; }
  const n = v.w * v.h;
  const data = new Float32Array(n);
  for (let i = 0; i < n; i++) data[i] = v.type === "normals" ? normalAt(v, i % v.w, Math.floor(i / v.w)).tilt : (v.mm ? v.mm[i] : v.raw[i]);
  let lo = Infinity, hi = -Infinity;
  for (const x of data) if (Number.isFinite(x)) { if (x < lo) lo = x; if (x > hi) hi = x; }
  if (!Number.isFinite(lo)) { setHidden(canvas, true); return; }
  if (hi - lo < 1e-9) { lo -= 0.5; hi += 0.5; }
  const bins = new Array(64).fill(0);
  for (const x of data) if (Number.isFinite(x)) bins[Math.min(63, Math.floor((x - lo) / (hi - lo) * 64))] += 1;
  setHidden(canvas, false);
  const ctx = canvas.getContext("2d");
  ctx.clearRect(0, 0, canvas.width, canvas.height);
  const top = Math.max(...bins);
  const unit = v.type === "normals" ? "tilt (degrees)" : (v.mm ? `height (mm, ${v.reader})` : "height (px units)");
  const [X, Y] = axes(ctx, [56, 10, canvas.width - 72, canvas.height - 52], [lo, hi], [0, top], unit, "pixels");
  ctx.fillStyle = "#6aa7e0";
  bins.forEach((c, i) => {
    const x0 = X(lo + (hi - lo) * i / 64), x1 = X(lo + (hi - lo) * (i + 1) / 64);
    ctx.fillRect(x0, Y(c), Math.max(1, x1 - x0 - 1), Y(0) - Y(c));
  });
  canvas.dataset.bins = JSON.stringify(bins);
}
$("histogram").addEventListener("click", () => {
  measure.hist = !measure.hist;
  $("histogram").classList.toggle("on", measure.hist);
  plotHistogram();
});

// -- colour map and legend ---------------------------------------------------------------------
function colourOf(t) {
  // a perceptually ordered map (dark blue, teal, yellow), t in [0, 1]
  const stops = [[13, 8, 135], [84, 2, 163], [139, 10, 165], [185, 50, 137], [219, 92, 104],
                 [244, 136, 73], [254, 188, 43], [240, 249, 33]];
  const x = Math.max(0, Math.min(1, t)) * (stops.length - 1);
  const i = Math.min(stops.length - 2, Math.floor(x)), f = x - i;
  return stops[i].map((a, k) => Math.round(a + (stops[i + 1][k] - a) * f));
}

async function drawColour() {
  const heat = $("heat"), legend = $("legend");
  if (!measure.colour || state.view !== "2d") { setHidden(heat, true); setHidden(legend, true); return; }
  const v = await loadValues();
  if (!v || v.type !== "height") { setHidden(heat, true); setHidden(legend, true); return; }
  const src = v.mm || v.raw;
  let lo = Infinity, hi = -Infinity;
  for (const x of src) if (Number.isFinite(x)) { if (x < lo) lo = x; if (x > hi) hi = x; }
  if (!(hi > lo)) hi = lo + 1;
  heat.width = v.w; heat.height = v.h;
  const ctx = heat.getContext("2d");
  const img = ctx.createImageData(v.w, v.h);
  for (let i = 0; i < src.length; i++) {
    const x = src[i];
    const c = Number.isFinite(x) ? colourOf((x - lo) / (hi - lo)) : [40, 40, 40];
    img.data[4 * i] = c[0]; img.data[4 * i + 1] = c[1]; img.data[4 * i + 2] = c[2]; img.data[4 * i + 3] = 255;
  }
  ctx.putImageData(img, 0, 0);
  setHidden(heat, false);
  const bar = legend.querySelector("canvas");
  const bctx = bar.getContext("2d");
  for (let y = 0; y < bar.height; y++) {
    const c = colourOf(1 - y / (bar.height - 1));
    bctx.fillStyle = `rgb(${c[0]},${c[1]},${c[2]})`; bctx.fillRect(0, y, bar.width, 1);
  }
  const unit = v.mm ? "mm" : "px units";
  const ticks = legend.querySelector(".ticks");
  empty(ticks);
  for (const t of [hi, (hi + lo) / 2, lo]) {
    const s = document.createElement("span"); s.textContent = `${fmt(t, 2)} ${unit}`; ticks.appendChild(s);
  }
  setHidden(legend, false);
  legend.dataset.lo = lo; legend.dataset.hi = hi;
}
$("colour").addEventListener("click", () => {
  measure.colour = !measure.colour;
  $("colour").classList.toggle("on", measure.colour);
  drawColour();
});

// -- scale bar ---------------------------------------------------------------------------------
function drawScaleBar() {
  const el = $("scalebar");
  const [w] = pictureSize();
  const r = $("preview").getBoundingClientRect();
  if (state.view !== "2d" || !w || !r.width) { setHidden(el, true); return; }
  const v = measure.values;
  const mine = v && v.node === $("preview").dataset.node && v.w === w;
  const perPx = mine && v.pxmm ? v.pxmm : 1;  // mm (or px) per pixel of the picture
  const unit = mine && v.pxmm ? "mm" : "px";
  const perCss = perPx * w / r.width;
  const len = niceStep(110 * perCss, 1);
  el.querySelector(".bar").style.width = `${len / perCss}px`;
  el.querySelector("span").textContent = `${+len.toPrecision(3)} ${unit}`;
  setHidden(el, false);
}

// -- zoom, pan, fit ----------------------------------------------------------------------------
function applyZoom() {
  const v2 = $("view2d");
  v2.style.transform = measure.zoom === 1 && !measure.tx && !measure.ty ? "" :
    `translate(${measure.tx}px, ${measure.ty}px) scale(${measure.zoom})`;
  v2.classList.toggle("zoomed", measure.zoom > 1);
  drawScaleBar();
  placeSplit();
}
function fit2d() { measure.zoom = 1; measure.tx = measure.ty = 0; applyZoom(); }

$("stage").addEventListener("wheel", (ev) => {
  if (state.view !== "2d") return;
  ev.preventDefault();
  const r = $("stage").getBoundingClientRect();
  const cx = ev.clientX - r.left, cy = ev.clientY - r.top;
  const z = Math.max(1, Math.min(32, measure.zoom * Math.exp(-ev.deltaY * 0.0015)));
  measure.tx = cx - (cx - measure.tx) * z / measure.zoom;
  measure.ty = cy - (cy - measure.ty) * z / measure.zoom;
  measure.zoom = z;
  if (z === 1) { measure.tx = measure.ty = 0; }
  applyZoom();
}, { passive: false });

let panFrom = null;
$("stage").addEventListener("pointerdown", (ev) => {
  if (state.view !== "2d") return;
  const free = !state.tool && ev.button === 0 && measure.zoom > 1;
  if (!(ev.button === 1 || free)) return;
  ev.preventDefault();
  panFrom = [ev.clientX - measure.tx, ev.clientY - measure.ty];
  $("stage").setPointerCapture(ev.pointerId);
});
$("stage").addEventListener("pointermove", (ev) => {
  if (!panFrom) return;
  measure.tx = ev.clientX - panFrom[0]; measure.ty = ev.clientY - panFrom[1];
  applyZoom();
});
$("stage").addEventListener("pointerup", () => { panFrom = null; });
$("stage").addEventListener("dblclick", () => {
  if (state.view === "2d") fit2d(); else if (window.relief3d) window.relief3d.fit();
});
$("fit").addEventListener("click", () => {
  if (state.view === "2d") fit2d(); else if (window.relief3d) window.relief3d.fit();
});
window.addEventListener("resize", () => { drawScaleBar(); placeSplit(); });

// -- A/B: hold the preview, compare it with the live one ---------------------------------------
function paramSet() {
  const out = {};
  for (const n of state.graph.nodes) for (const p of n.params) out[`${n.id}.${p.name}`] = p.value;
  return out;
}

function heldElement() { return state.view === "3d" ? $("held3d") : $("held2d"); }

function placeSplit() {
  const line = $("split-line");
  if (!measure.held) { setHidden(line, true); return; }
  const el = heldElement();
  const pct = +$("split").value;
  el.style.clipPath = `inset(0 ${100 - pct}% 0 0)`;
  const r = el.getBoundingClientRect(), s = $("stage").getBoundingClientRect();
  setHidden(line, el.hidden || !r.width);
  line.style.left = `${r.left - s.left + r.width * pct / 100 - 1}px`;
}

function listAB() {
  const box = $("ab");
  if (!measure.held) { setHidden(box, true); empty(box); return; }
  const a = measure.held.params, b = paramSet();
  const keys = Object.keys(b).filter((k) => JSON.stringify(a[k]) !== JSON.stringify(b[k]));
  setHidden(box, false); empty(box);
  const col = (title, set, other) => {
    const div = document.createElement("div");
    const h = document.createElement("strong"); h.textContent = title; div.appendChild(h);
    const ul = document.createElement("ul");
    const shown = keys.length ? keys : [];
    for (const k of shown) {
      const li = document.createElement("li"); li.className = "diff";
      li.textContent = `${k} = ${JSON.stringify(set[k])}`; ul.appendChild(li);
    }
    const changed = (state.status && state.status.changed) || [];
    for (const c of changed) {
      const k = `${c.node}.${c.param}`;
      if (shown.includes(k) || !(k in set)) continue;
      const li = document.createElement("li"); li.textContent = `${k} = ${JSON.stringify(set[k])}`; ul.appendChild(li);
    }
    if (!ul.children.length) { const li = document.createElement("li"); li.textContent = "the recipe's values"; ul.appendChild(li); }
    div.appendChild(ul);
    box.appendChild(div);
  };
  col(`A (held, change ${measure.held.change}, ${measure.held.node})`, a, b);
  col(`B (live, change ${state.change})`, b, a);
  box.dataset.differ = keys.length;
}

function release() {
  measure.held = null;
  for (const id of ["held2d", "held3d"]) { setHidden($(id), true); $(id).removeAttribute("src"); }
  if (state.heldUrl) { URL.revokeObjectURL(state.heldUrl); state.heldUrl = null; }
  $("hold").classList.remove("on"); $("hold").textContent = "Hold";
  setHidden($("split-box"), true);
  placeSplit(); listAB();
}

$("hold").addEventListener("click", () => {
  if (measure.held) { release(); return; }
  let src;
  if (state.view === "3d") {
    if (!window.relief3d) return;
    src = window.relief3d.snapshot();
  } else if (!$("heat").hidden) {
    src = $("heat").toDataURL("image/png");
  } else {
    src = $("preview").src;
    if (!src) return;
    state.heldUrl = src;  // kept until released
  }
  measure.held = { view: state.view, params: paramSet(), change: +($("preview").dataset.change || state.change),
                   node: previewNode() };
  if (state.view === "3d") measure.held.change = +($("canvas3d").dataset.change || state.change);
  const el = heldElement();
  el.src = src; setHidden(el, false);
  $("hold").classList.add("on"); $("hold").textContent = "Release A";
  setHidden($("split-box"), false);
  el.onload = placeSplit;
  placeSplit(); listAB();
});
$("split").addEventListener("input", placeSplit);

// -- hooks -------------------------------------------------------------------------------------
let eager = null;
hooks.shown.push((node, port, change, type) => {
  // a new picture: what is measured on it follows
  const v = measure.values;
  if (v && v.node !== node) { measure.line = null; setHidden($("profile-plot"), true); }
  if (measure.held) {
    setHidden($("held2d"), measure.held.view !== "2d" || state.view !== "2d");
    setHidden($("held3d"), measure.held.view !== "3d" || state.view !== "3d");
  }
  clearTimeout(eager);
  const wanted = measure.line || measure.colour || measure.hist;
  if (type === "height" || type === "normals") {
    // fetched soon after the picture (the readout, the scale bar in mm), sooner if a tool
    // is on; not at all if a newer change comes first
    eager = setTimeout(async () => {
      await loadValues();
      drawScaleBar();
      if (measure.line) plotProfile();
      if (measure.colour) drawColour();
      if (measure.hist) plotHistogram();
    }, wanted ? 0 : 250);
  } else {
    setHidden($("heat"), true); setHidden($("legend"), true); setHidden($("hist-plot"), true);
  }
  drawScaleBar(); placeSplit(); listAB();
});
hooks.status.push(() => { if (measure.held) listAB(); });
hooks.view.push((view) => {
  // what belongs to the picture is hidden in 3D, and shown again with the picture
  if (view === "3d") {
    for (const id of ["scalebar", "legend", "heat", "held2d"]) setHidden($(id), true);
    setText($("readout"), "");
  } else {
    setHidden($("held3d"), true);
    if (measure.held && measure.held.view === "2d") setHidden($("held2d"), false);
  }
  if (measure.held && measure.held.view === "3d" && view === "3d") setHidden($("held3d"), false);
  placeSplit();
});
