// relief studio: the page. Plain JavaScript, no build step, nothing fetched from elsewhere.
// It talks to the JSON API of studio/server.py (see the README) with the session's token.
"use strict";

const TOKEN = document.querySelector('meta[name="relief-token"]').content;
const $ = (id) => document.getElementById(id);
// what a status event changes is written only where it differs: an unchanged page then draws
// no new frame (a software-rendered browser spends tens of ms on each)
function setText(el, text) { if (el.textContent !== text) el.textContent = text; }
// children removed, where there are any (setText(el, "") keeps children that hold no text)
function empty(el) { if (el.firstChild) el.textContent = ""; }
function setAttr(el, name, value) {
  const v = String(value);
  if (el.getAttribute(name) !== v) el.setAttribute(name, v);
}
function setHidden(el, on) { if (el.hidden !== !!on) el.hidden = !!on; }

const state = {
  graph: null,        // GET /api/graph
  selected: null,     // node id (its params are shown)
  pinned: null,       // node id whose preview stays shown while others are edited, or null
  change: 0,          // the newest change this page made or saw
  status: null,       // the newest status (event stream)
  previewAbort: null, // the preview request in flight
  sizes: {},          // node -> [width, height] of its full-size picture
  tool: null,         // null | {kind: "rect", param, length} | {kind: "paint", target} | {kind: "profile"}
  fieldErrors: {},    // "node.param" -> message
  view: "2d",         // "2d" | "3d": how the preview shows a mesh or a height
  previewBusy: false, // a preview request is in flight
  busyShown: false,   // ... for long enough to be shown (dimmed, with its percent)
  shownType: null,    // the port type of the picture shown
  messages: [],       // {el, change}: messages that hold while the change number stays
};
const hooks = { shown: [], status: [], cleared: [], view: [] };  // measure.js and view3d.js listen here

// -- the API ------------------------------------------------------------------------------------
async function api(method, path, body) {
  const opts = { method, headers: { "X-Relief-Token": TOKEN } };
  if (body !== undefined) {
    opts.headers["Content-Type"] = "application/json";
    opts.body = JSON.stringify(body);
  }
  const resp = await fetch(path, opts);
  let data = null;
  try { data = await resp.json(); } catch (e) { data = { error: `${resp.status} ${resp.statusText}` }; }
  if (!resp.ok) { const err = new Error(data.error || resp.statusText); err.info = data; throw err; }
  return data;
}

function say(text, bad, where, opts) {
  // a message beside the control that caused it ("where": an element id); it goes away when
  // the state it describes does: at the next change (opts.keep: it holds through changes)
  const m = $(where || "message");
  m.textContent = "";
  if (opts && opts.nodes) m.append(...opts.nodes); else m.textContent = text || "";
  m.title = text || "";
  m.classList.toggle("bad", !!bad);
  if (!where) m.className = bad ? "error" : "dim";
  state.messages = state.messages.filter((x) => x.el !== m);
  if (text && !(opts && opts.keep)) state.messages.push({ el: m, change: state.change });
}

function clearStaleMessages(change) {
  state.messages = state.messages.filter((x) => {
    if (change <= x.change) return true;  // an older status, sent before the message
    x.el.textContent = ""; x.el.title = "";
    return false;
  });
}

let gestureSeq = 0;
function newGesture() { gestureSeq += 1; return `g${Date.now().toString(36)}-${gestureSeq}`; }

// -- setting params: one request in flight per field, the newest value wins (coalescing) -------
const pending = {};  // "node.param" -> {value, busy}

function setParam(node, param, value, gesture) {
  // gesture: changes that name the same one are one undo step (a slider drag)
  const key = `${node}.${param}`;
  const slot = pending[key] || (pending[key] = { busy: false, value: undefined, has: false });
  slot.value = value; slot.has = true; slot.gesture = gesture || newGesture();
  if (!slot.busy) pump(node, param, slot);
}

async function pump(node, param, slot) {
  slot.busy = true;
  while (slot.has) {
    const value = slot.value, gesture = slot.gesture; slot.has = false;
    try {
      const r = await api("POST", "/api/set", { node, param, value, gesture });
      state.change = Math.max(state.change, r.change);
      delete state.fieldErrors[`${node}.${param}`];
      markField(node, param, null);  // (the change's number is shown with its status)
      updateValue(node, param, value);
      refreshPreview();
    } catch (e) {
      state.fieldErrors[`${node}.${param}`] = e.message;
      markField(node, param, e.message);
    }
  }
  slot.busy = false;
}

function updateValue(node, param, value) {
  const n = nodeById(node);
  if (!n) return;
  const p = n.params.find((q) => q.name === param);
  if (p) { p.value = value; p.source = "studio"; }
}

function markField(node, param, message) {
  if (node !== state.selected) return;
  const f = document.querySelector(`.field[data-param="${CSS.escape(param)}"]`);
  if (!f) return;
  f.classList.toggle("bad", !!message);
  setText(f.querySelector(".error"), message || "");
  setHidden(f.querySelector(".error"), !message);
}

// -- the graph ----------------------------------------------------------------------------------
const NODE_W = 132, NODE_H = 42, GAP_X = 14, GAP_Y = 22;  // flows top to bottom

function nodeById(id) { return state.graph.nodes.find((n) => n.id === id); }

function drawGraph() {
  const svg = $("graph");
  svg.textContent = "";
  const NS = "http://www.w3.org/2000/svg";
  const pos = {};
  let maxX = 0, maxY = 0;
  for (const n of state.graph.nodes) {
    const [depth, index] = state.graph.layout[n.id];
    const x = 8 + index * (NODE_W + GAP_X), y = 8 + depth * (NODE_H + GAP_Y);
    pos[n.id] = [x, y];
    maxX = Math.max(maxX, x + NODE_W); maxY = Math.max(maxY, y + NODE_H);
  }
  svg.setAttribute("viewBox", `0 0 ${maxX + 8} ${maxY + 8}`);
  svg.setAttribute("width", maxX + 8);
  svg.setAttribute("height", maxY + 8);
  for (const e of state.graph.edges) {
    const [x1, y1] = pos[e.from], [x2, y2] = pos[e.to];
    const p = document.createElementNS(NS, "path");
    const ax = x1 + NODE_W / 2, ay = y1 + NODE_H, bx = x2 + NODE_W / 2, by = y2;
    p.setAttribute("d", `M${ax},${ay} C${ax},${ay + 18} ${bx},${by - 18} ${bx},${by}`);
    p.setAttribute("class", "wire");
    const t = document.createElementNS(NS, "title");
    t.textContent = `${e.from}.${e.port} → ${e.to}.${e.input}`;
    p.appendChild(t);
    svg.appendChild(p);
  }
  for (const n of state.graph.nodes) {
    const [x, y] = pos[n.id];
    const g = document.createElementNS(NS, "g");
    g.setAttribute("class", "node");
    g.setAttribute("data-node", n.id);
    g.setAttribute("transform", `translate(${x},${y})`);
    const r = document.createElementNS(NS, "rect");
    r.setAttribute("class", "box"); r.setAttribute("width", NODE_W); r.setAttribute("height", NODE_H);
    const title = document.createElementNS(NS, "title");
    title.textContent = `${n.id} (${n.type}): ${n.doc}`;
    r.appendChild(title);
    const bar = document.createElementNS(NS, "rect");
    bar.setAttribute("class", "bar"); bar.setAttribute("x", 0); bar.setAttribute("y", NODE_H - 3);
    bar.setAttribute("height", 3); bar.setAttribute("width", 0);
    const t1 = document.createElementNS(NS, "text");
    t1.setAttribute("x", 8); t1.setAttribute("y", 17); t1.textContent = n.id;
    const t2 = document.createElementNS(NS, "text");
    t2.setAttribute("x", 8); t2.setAttribute("y", 32); t2.setAttribute("class", "type"); t2.textContent = n.type;
    const t3 = document.createElementNS(NS, "text");
    t3.setAttribute("x", NODE_W - 8); t3.setAttribute("y", 17); t3.setAttribute("class", "secs");
    t3.setAttribute("text-anchor", "end");
    g.append(r, bar, t1, t2, t3);
    g.addEventListener("click", () => select(n.id));
    svg.appendChild(g);
  }
  paintStatus();
}

let statusHeld = false;  // a status event not drawn yet (listen)
function releaseStatus() { if (statusHeld) { statusHeld = false; paintStatus(); } }

function paintStatus() {
  const s = state.status;
  if (s) setText($("change"), `change ${s.change}`);
  const blocked = (s && s.blocked) || {};
  for (const g of document.querySelectorAll("#graph .node")) {
    const id = g.getAttribute("data-node");
    const st = s && s.nodes[id];
    const by = blocked[id];
    const shown = by && st && st.state !== "running" && st.state !== "computed" && st.state !== "cached" ?
      "blocked" : (st ? st.state : "idle");
    setAttr(g, "class", `node ${shown}${id === state.selected ? " selected" : ""}`);
    setAttr(g, "data-state", shown);
    const secs = g.querySelector("text.secs");
    const bar = g.querySelector("rect.bar");
    if (!st) continue;
    setText(secs, shown === "blocked" ? `blocked by ${by}` : st.state === "running" ?
      (st.total > 1 ? `${Math.round(100 * st.done / st.total)}%` : "…") :
      (st.state === "computed" || st.state === "cached" || st.state === "stale") ?
        (st.state === "cached" ? "cached" : `${st.seconds.toFixed(2)} s`) :
        (st.state === "idle" ? "" : st.state));
    setAttr(bar, "width", st.state === "running" && st.total > 1 ? NODE_W * st.done / st.total : 0);
    setText(g.querySelector("rect.box title"),
      `${id}: ${shown}` + (by ? ` by ${by}` : "") + (st.error ? `\n${st.error.error}` : ""));
  }
  if (s) {
    clearStaleMessages(s.change);
    paintHistory(s.history);
    const st = $("startup");
    setHidden(st, !(s.startup && s.startup.length));
    setText(st, st.hidden ? "" : `start-up values (not in the file): ${s.startup.join(", ")}`);
    setAttr(st, "title", "given with --set when the studio started: session values; Save asks before writing them");
    showBusy();
    showBlocked();
    for (const f of hooks.status) f(s);
  }
  if (s && state.selected && s.nodes[state.selected]) {
    const err = s.nodes[state.selected].error;
    const box = $("node-error");
    setHidden(box, !err || s.nodes[state.selected].state !== "failed");
    setText(box, err ? err.error : "");
  }
  if (s) {
    const w = $("warnings");
    const key = JSON.stringify(s.warnings);
    if (w.dataset.key !== key) {
      w.dataset.key = key;
      w.textContent = "";
      for (const text of s.warnings) { const li = document.createElement("li"); li.textContent = text; w.appendChild(li); }
    }
    if ($("undo").disabled !== !s.undo) $("undo").disabled = !s.undo;
    if ($("redo").disabled !== !s.redo) $("redo").disabled = !s.redo;
  }
}

function paintHistory(h) {
  if (!h) return;
  const ol = $("history");
  const key = JSON.stringify(h);
  if (ol.dataset.key === key) return;
  ol.dataset.key = key;
  ol.textContent = "";
  const add = (label, steps, cls) => {
    const li = document.createElement("li");
    li.textContent = label; li.className = cls; li.dataset.steps = steps;
    li.title = steps === h.done.length ? "the state now" : "go back (or forward) to this step";
    li.addEventListener("click", () => goto(steps));
    ol.appendChild(li);
  };
  add("(the recipe as opened)", 0, h.done.length === 0 ? "now" : "");
  h.done.forEach((label, i) => add(label, i + 1, i + 1 === h.done.length ? "now" : ""));
  h.undone.forEach((label, i) => add(label, h.done.length + i + 1, "undone"));
}

async function goto(steps) {
  try {
    const r = await api("POST", "/api/history", { steps });
    state.change = Math.max(state.change, r.change);
    await reloadGraph();
    refreshPreview();
  } catch (e) { say(e.message, true, "msg-history"); }
}

function upstream(id) {
  // the node and every node it reads from (the ones its preview computes)
  const out = new Set([id]);
  const stack = [id];
  while (stack.length) {
    const n = stack.pop();
    for (const e of state.graph.edges) if (e.to === n && !out.has(e.from)) { out.add(e.from); stack.push(e.from); }
  }
  return out;
}

function showBusy() {
  // a computing preview is dimmed, with its percent: the nodes it needs that are done, and
  // the running one's own progress (ctx.progress)
  const stage = $("stage"), busy = $("busy");
  const s = state.status;
  stage.classList.toggle("busy", state.busyShown);
  if (!state.busyShown || !s || !previewNode()) { setHidden(busy, true); return; }
  const need = [...upstream(previewNode())];
  let done = 0;
  for (const id of need) {
    const st = s.nodes[id];
    if (!st) continue;
    if ((st.state === "computed" || st.state === "cached") && st.change >= state.previewAfter) done += 1;
    else if (st.state === "running" && st.total) done += st.done / st.total;
  }
  const pct = Math.min(99, Math.floor(100 * done / Math.max(1, need.length)));
  setHidden(busy, false);
  setText(busy, `computing… ${pct}%` + (s.running ? ` (${s.running})` : ""));
  setAttr(busy, "data-percent", pct);
}

function showBlocked() {
  // the preview's node, blocked by a failed node upstream: said in the pane
  const s = state.status, node = previewNode();
  if (!s || !node) return;
  const by = s.blocked && s.blocked[node];
  const st = s.nodes[node];
  const pane = $("pane-error");
  if (st && st.state === "failed" && st.error) {
    setHidden(pane, false); setAttr(pane, "class", ""); setText(pane, `${node} failed: ${st.error.error}`);
  } else if (by && !(st && (st.state === "computed" || st.state === "cached" || st.state === "running"))) {
    const e = s.nodes[by] && s.nodes[by].error;
    setHidden(pane, false); setAttr(pane, "class", "blocked");
    setText(pane, `blocked by ${by}` + (e ? `: ${e.error}` : ""));
  } else if (pane.dataset.sticky !== "1") {
    setHidden(pane, true);
  }
}

// -- the params of the selected node ------------------------------------------------------------
function select(id) {
  const again = state.selected === id;
  state.selected = id;
  if (!again) stopTool();
  const n = nodeById(id);
  $("node-title").textContent = `${n.id} (${n.type})`;
  $("node-doc").textContent = n.doc;
  buildForm(n);
  if (!state.pinned) { fillPorts(n); refreshPreview(); }
  paintStatus();
}

function previewNode() { return state.pinned || state.selected; }

function fillPorts(n) {
  const port = $("port");
  port.textContent = "";
  for (const o of n.outputs) {
    const opt = document.createElement("option");
    opt.value = o.name; opt.textContent = `${o.name}: ${o.type}`; opt.title = o.doc || "";
    port.appendChild(opt);
  }
  showLight();
}

function portType() {
  const n = nodeById(previewNode());
  if (!n) return null;
  const out = n.outputs.find((o) => o.name === $("port").value) || n.outputs[0];
  return out.type;
}

function showLight() {
  const t = portType();
  const solid = t === "height" || t === "mesh";
  setHidden($("views"), !solid);
  if (state.viewFor !== previewNode()) state.view = t === "mesh" ? "3d" : "2d";  // a new node
  if (!solid) state.view = "2d";
  state.viewFor = previewNode();
  $("view-2d").classList.toggle("on", state.view === "2d");
  $("view-3d").classList.toggle("on", state.view === "3d");
  const lit = solid;
  for (const id of ["light-az", "light-el"]) setHidden($(id), !lit);
  setHidden($("shading-box"), state.view !== "3d");
  setHidden($("measure-tools"), !(state.view === "2d" && (t === "height" || t === "normals")));
}

function bounds(p) {
  const lo = p.ge !== undefined ? p.ge : p.gt;
  const hi = p.le !== undefined ? p.le : p.lt;
  return [lo, hi];
}

function niceUp(v) {
  const e = Math.pow(10, Math.floor(Math.log10(v)));
  return [1, 2, 5, 10].map((m) => m * e).find((x) => x >= v);
}

function sliderScale(p) {
  // a slider over a working range inside the declared one: up to 4 times the value or the
  // default (at least 1), never past the declared bounds; the number field beside it takes
  // anything the declaration allows. Log steps only for a range of positive numbers that
  // spans more than three decades.
  const val = p.value === null ? 0 : p.value, def = p.default === null ? 0 : p.default;
  const soft = niceUp(Math.max(1, 4 * Math.max(Math.abs(val), Math.abs(def))));
  let lo = p.ge !== undefined ? p.ge : p.gt;
  let hi = p.le !== undefined ? p.le : p.lt;
  hi = hi === undefined ? soft : Math.min(hi, Math.max(soft, lo === undefined ? soft : lo + 1));
  if (lo === undefined) lo = (val < 0 || def < 0) ? -hi : 0;
  else lo = Math.max(lo, -hi);
  if (p.kind === "int") return { min: Math.ceil(lo), max: Math.floor(hi), step: 1, to: (v) => v, from: (s) => s };
  const open = p.gt !== undefined;  // lo itself is refused
  if (lo > 0 && hi / lo > 1000) {
    const a = Math.log10(lo), b = Math.log10(hi);
    return { min: 0, max: 1000, step: 1,
             to: (v) => 1000 * (Math.log10(Math.max(v, lo)) - a) / (b - a),
             from: (s) => +Math.pow(10, a + (b - a) * s / 1000).toPrecision(4) };
  }
  const step = (hi - lo) / 1000;
  return { min: lo, max: hi, step, to: (v) => v,
           from: (s) => (open && s <= lo ? lo + step : s) };
}

function isRect(p) {
  // rectangles [x, y, w, h] and points [x, y] that may be given as fractions of the picture
  return p.kind === "list" && p.frac;
}

function buildForm(n) {
  const form = $("params");
  form.textContent = "";
  for (const p of n.params) {
    const f = document.createElement("div");
    f.className = "field";
    f.dataset.param = p.name;
    f.title = p.doc + (p.range ? ` (${p.range})` : "");
    const label = document.createElement("label");
    label.textContent = p.name;
    const src = document.createElement("span");
    src.className = "src"; src.textContent = p.source;
    label.appendChild(src);
    f.appendChild(label);
    const row = document.createElement("div");
    row.className = "row";
    f.appendChild(row);
    const send = (v, gesture) => { setText(src, "studio"); setParam(n.id, p.name, v, gesture); };
    const reset = document.createElement("button");
    reset.type = "button"; reset.className = "reset"; reset.textContent = "↺";
    reset.title = `reset to the default (${JSON.stringify(p.default)})`;
    reset.dataset.reset = p.name;
    reset.addEventListener("click", () => {
      send(p.default); updateValue(n.id, p.name, p.default); buildForm(n);
    });
    label.appendChild(reset);
    if (p.kind === "float" || p.kind === "int") {
      const num = document.createElement("input");
      num.type = "number"; num.name = p.name; num.value = p.value === null ? "" : p.value;
      num.step = p.kind === "int" ? "1" : "any";
      const sc = sliderScale(p);
      if (!(p.choices && p.choices.length)) {
        const s = document.createElement("input");
        s.type = "range"; s.min = sc.min; s.max = sc.max; s.step = sc.step;
        s.value = p.value === null ? sc.min : sc.to(p.value);
        s.dataset.param = p.name;
        // one gesture from pointer down to up (a drag is one undo step); keys: one gesture
        // until they pause
        let drag = null, keys = null, keysAt = 0;
        s.addEventListener("pointerdown", () => { drag = newGesture(); });
        const end = () => { drag = null; };
        s.addEventListener("pointerup", end);
        s.addEventListener("pointercancel", end);
        s.addEventListener("input", () => {
          let v = sc.from(+s.value);
          v = p.kind === "int" ? Math.round(v) : +(+v).toPrecision(6);
          let g = drag;
          if (!g) {
            if (!keys || performance.now() - keysAt > 800) keys = newGesture();
            keysAt = performance.now(); g = keys;
          }
          // the field shows the value sent, which is no longer typing (see typing)
          num.value = v; num.defaultValue = num.value; send(v, g);
        });
        num.addEventListener("change", () => { s.value = sc.to(+num.value); });
        row.appendChild(s);
      }
      num.addEventListener("change", () => send(num.value === "" ? null : +num.value));
      row.appendChild(num);
    } else if (p.kind === "choice") {
      const sel = document.createElement("select");
      sel.name = p.name;
      for (const c of p.choices) {
        const o = document.createElement("option"); o.value = c; o.textContent = c;
        if (c === p.value) o.selected = true;
        sel.appendChild(o);
      }
      sel.addEventListener("change", () => send(sel.value));
      row.appendChild(sel);
    } else if (p.kind === "bool") {
      const cb = document.createElement("input");
      cb.type = "checkbox"; cb.name = p.name; cb.checked = !!p.value;
      cb.addEventListener("change", () => send(cb.checked));
      row.appendChild(cb);
    } else {
      const txt = document.createElement("input");
      txt.type = "text"; txt.name = p.name;
      txt.value = p.value === null ? "" : (p.kind === "list" ? JSON.stringify(p.value) : p.value);
      txt.placeholder = p.kind === "list" ? "[a, b, ...] or empty" : (p.kind === "path" ? "file path, from the recipe's folder" : "");
      txt.addEventListener("change", () => {
        let v = txt.value.trim();
        if (p.kind === "list") {
          if (v === "" || v === "null") v = null;
          else {
            try { v = JSON.parse(v.startsWith("[") || v.startsWith("{") ? v : `[${v}]`); }
            catch (e) { markField(n.id, p.name, `${p.name}: not a list of numbers: ${txt.value.slice(0, 40)}`); return; }
          }
        } else if (v === "" && (p.nullable || p.kind === "path")) v = null;
        send(v);
      });
      row.appendChild(txt);
      if (isRect(p)) {
        const b = document.createElement("button");
        b.type = "button"; b.textContent = "Drag";
        b.title = "drag the rectangle (or click the point) on the preview";
        b.dataset.rect = p.name;
        b.addEventListener("click", () => startRect(p, txt, b));
        row.appendChild(b);
      }
    }
    const err = document.createElement("div");
    err.className = "error"; err.hidden = true;
    f.appendChild(err);
    form.appendChild(f);
    const known = state.fieldErrors[`${n.id}.${p.name}`];
    if (known) markField(n.id, p.name, known);
  }
  // inputs of type mask (from the declarations): each may be painted on the picture
  for (const inp of maskInputs(n)) {
    const f = document.createElement("div");
    f.className = "field port";
    f.dataset.port = inp.name;
    f.title = (inp.doc ? `${inp.doc}; ` : "") + "paint it on the picture: the PNG is saved " +
      "beside the recipe and read by a load_mask node wired to this input";
    const label = document.createElement("label");
    label.textContent = `in.${inp.name}`;
    const src = document.createElement("span");
    src.className = "src";
    src.textContent = inp.source ? `← ${inp.source.node}.${inp.source.port}` :
      (inp.optional ? "not connected" : "required");
    label.appendChild(src);
    const row = document.createElement("div");
    row.className = "row";
    const b = document.createElement("button");
    b.type = "button"; b.textContent = "Paint";
    b.dataset.paint = inp.name;
    b.title = `paint the ${inp.name} mask (white = painted)`;
    b.addEventListener("click", () => togglePaint({ node: n.id, port: inp.name }));
    row.appendChild(b);
    f.append(label, row);
    form.appendChild(f);
  }
}

function maskInputs(n) { return n.inputs.filter((i) => i.type === "mask"); }

// -- the preview --------------------------------------------------------------------------------
// A preview is shown as computing (dimmed, "computing…", its percent, the status events)
// once it has taken BUSY_MS, the delay up to which an answer still feels part of the gesture:
// a quicker one replaces the picture, and the graph's states, in one frame (docs/studio.md)
const BUSY_MS = 1000;
let busyTimer = null;
function setBusy(on) {
  state.previewBusy = on;
  clearTimeout(busyTimer);
  if (on) {
    busyTimer = setTimeout(() => {
      if (!state.previewBusy) return;
      state.busyShown = true;
      setText($("preview-state"), "computing…");
      showBusy();
      releaseStatus();
    }, BUSY_MS);
  } else {
    if (state.busyShown) { state.busyShown = false; showBusy(); }
    releaseStatus();
  }
}

function paneError(text) {
  // a failed preview: its one-line error in the pane, in place of a picture
  const pane = $("pane-error");
  setHidden(pane, !text); setAttr(pane, "class", ""); setText(pane, text || "");
  setAttr(pane, "data-sticky", text ? "1" : "");
  $("preview").style.visibility = text ? "hidden" : "";
}

async function refreshPreview() {
  if (!previewNode()) return;
  showLight();
  const node = previewNode();
  const port = $("port").value;
  setHidden($("view2d"), state.view === "3d");
  setHidden($("view3d"), state.view !== "3d");
  state.previewAfter = state.change;
  for (const f of hooks.view) f(state.view);
  if (state.view === "3d") { show3d(node, port); return; }
  if (state.previewAbort) state.previewAbort.abort();
  const ctl = new AbortController();
  state.previewAbort = ctl;
  const q = new URLSearchParams({ node, after: state.change, port, azimuth: $("azimuth").value,
                                  elevation: $("elevation").value, token: TOKEN });
  setBusy(true);
  try {
    const resp = await fetch(`/api/preview?${q}`, { signal: ctl.signal });
    if (!resp.ok) {
      let msg = `${resp.status}`;
      try { msg = (await resp.json()).error; } catch (e) { /* keep the status */ }
      throw new Error(msg);
    }
    const blob = await resp.blob();
    if (state.previewAbort !== ctl) return;
    const size = resp.headers.get("X-Relief-Size");
    if (size) state.sizes[node] = size.split(" ").map(Number);
    const img = $("preview");
    const old = img.src;
    img.onload = () => {
      if (old && old.startsWith("blob:") && old !== state.heldUrl) URL.revokeObjectURL(old);
      img.dataset.change = resp.headers.get("X-Relief-Change");
      img.dataset.node = node;
      img.dataset.port = port;
      state.shownType = resp.headers.get("X-Relief-Type");
      $("preview-state").textContent = `change ${img.dataset.change}`;
      fitOverlay();
      for (const f of hooks.shown) f(node, port, +img.dataset.change, state.shownType);
      // the page's own changes, drawn in the picture's frame
      paneError(null);
      setHidden($("preview-error"), true);
      setText($("preview-title"), `${node}`);
      if (state.previewAbort === ctl) setBusy(false);
      // the time the new picture reached the screen (read by bench/bench_studio.py)
      requestAnimationFrame(() => { img.dataset.paintedAt = performance.now().toFixed(1); });
    };
    img.onerror = () => {
      if (state.previewAbort === ctl) setBusy(false);
      paneError(`${node}: the picture sent could not be shown`);
    };
    img.src = URL.createObjectURL(blob);
  } catch (e) {
    if (e.name === "AbortError") return;
    if (state.previewAbort === ctl) setBusy(false);
    $("preview-state").textContent = "";
    $("preview-title").textContent = `${node}`;
    paneError(e.message);
  }
}

function show3d(node, port) {
  // the 3D view (view3d.js, a module: it may load after this script)
  const go = () => window.relief3d.show(node, port, state.change);
  if (state.previewAbort) { state.previewAbort.abort(); state.previewAbort = null; }
  if (window.relief3d) go();
  else document.addEventListener("relief3d", go, { once: true });
}

// -- drawing on the picture: rectangles and painted masks ---------------------------------------
const overlay = $("overlay");
const octx = overlay.getContext("2d");
let paintCanvas = null;  // full-size mask being painted (white = painted)

function pictureSize() {
  const s = state.sizes[previewNode()];
  const img = $("preview");
  return s || [img.naturalWidth, img.naturalHeight];
}

function fitPicture() {
  // the picture as large as the pane allows (small pictures are scaled up, pixels kept sharp)
  const img = $("preview");
  const [w, h] = [img.naturalWidth, img.naturalHeight];
  if (!w || !h) return;
  const pane = $("preview-pane");
  const room = Math.max(160, pane.clientWidth - 20);
  const tall = Math.max(160, window.innerHeight - 250);
  const k = Math.min(room / w, tall / h, Math.max(1, 900 / w));
  img.style.width = `${Math.round(w * k)}px`;
  img.style.height = `${Math.round(h * k)}px`;
}
window.addEventListener("resize", fitPicture);

function fitOverlay() {
  const [w, h] = pictureSize();
  // a canvas given a size anew is cleared and made again, even at the same size
  if (overlay.width !== w) overlay.width = w;
  if (overlay.height !== h) overlay.height = h;
  fitPicture();
  drawOverlay();
}

function shownRects() {
  // the rectangles and points the selected node's params hold now, in pixels of the picture
  // (drawn on its own preview, so that a dragged rectangle stays drawn)
  const n = nodeById(state.selected);
  if (!n || previewNode() !== n.id) return [];
  const [w, h] = pictureSize();
  const out = [];
  for (const p of n.params) {
    if (!isRect(p) || p.value === null || p.value === undefined) continue;
    let v = p.value, frac = false;
    if (v && !Array.isArray(v) && Array.isArray(v.frac)) { v = v.frac; frac = true; }
    if (!Array.isArray(v) || (v.length !== 4 && v.length !== 2)) continue;
    const k = frac ? [w, h, w, h] : [1, 1, 1, 1];
    const px = v.map((x, i) => +x * k[i]);
    out.push({ name: p.name, rect: px.length === 4 ? px : [px[0] - 2, px[1] - 2, 4, 4],
               active: state.tool && state.tool.param === p.name });
  }
  return out;
}

function drawOverlay(rect) {
  octx.clearRect(0, 0, overlay.width, overlay.height);
  if (paintCanvas && state.tool && state.tool.kind === "paint") {
    octx.globalAlpha = 0.45;
    octx.drawImage(paintCanvas, 0, 0, overlay.width, overlay.height);
    octx.globalAlpha = 1;
  }
  const lw = Math.max(1, overlay.width / 300);
  const dragging = rect && state.tool && state.tool.kind === "rect" ? state.tool.param : null;
  for (const r of shownRects()) {
    if (r.name === dragging) continue;
    octx.strokeStyle = r.active ? "#ffd24a" : "rgba(255, 210, 74, 0.6)"; octx.lineWidth = lw;
    octx.setLineDash(r.active ? [6, 4] : [3, 3]);
    octx.strokeRect(r.rect[0], r.rect[1], r.rect[2], r.rect[3]);
  }
  if (rect) {
    octx.strokeStyle = "#ffd24a"; octx.lineWidth = lw;
    octx.setLineDash([6, 4]);
    octx.strokeRect(rect[0], rect[1], rect[2], rect[3]);
  }
  octx.setLineDash([]);
  for (const f of hooks.cleared) f(octx, lw);
}

function toPicture(ev) {
  const r = overlay.getBoundingClientRect();
  const [w, h] = pictureSize();
  return [Math.max(0, Math.min(w, (ev.clientX - r.left) * w / r.width)),
          Math.max(0, Math.min(h, (ev.clientY - r.top) * h / r.height))];
}

function stopTool() {
  state.tool = null;
  overlay.classList.add("idle");
  $("paint").classList.remove("on");
  $("paint-tools").hidden = true;
  for (const b of document.querySelectorAll("button[data-rect], button[data-paint], #profile")) b.classList.remove("on");
  $("tool-hint").textContent = "Select a node; its output shows here.";
  drawOverlay();
}

function startRect(p, txt, button) {
  if (state.tool && state.tool.param === p.name) { stopTool(); return; }
  stopTool();
  const len = Array.isArray(p.length) ? Math.max(...p.length) : p.length;
  state.tool = { kind: "rect", param: p.name, length: len, txt };
  button.classList.add("on");
  overlay.classList.remove("idle");
  $("tool-hint").textContent = len === 2 ? `click the point for ${p.name}` : `drag the rectangle for ${p.name}`;
}

function rectPixels(a, b, length) {
  // pixels of the full-size picture: [x, y, w, h] (or the point [x, y])
  const x = Math.round(Math.min(a[0], b[0])), y = Math.round(Math.min(a[1], b[1]));
  if (length === 2) return [Math.round(b[0]), Math.round(b[1])];
  return [x, y, Math.max(1, Math.round(Math.abs(b[0] - a[0]))), Math.max(1, Math.round(Math.abs(b[1] - a[1])))];
}

function rectValue(px, length) {
  // as a fraction of the picture, {frac: [...]}, so that the recipe works on any model size
  const [w, h] = pictureSize();
  const f = (v, d) => Math.min(1, Math.max(0, Math.round(v / d * 10000) / 10000));
  if (length === 2) return { frac: [f(px[0], w), f(px[1], h)] };
  const x = f(px[0], w), y = f(px[1], h);
  const room = (v) => Math.floor((1 - v) * 10000) / 10000;
  return { frac: [x, y, Math.max(0.0001, Math.min(f(px[2], w), room(x))),
                  Math.max(0.0001, Math.min(f(px[3], h), room(y)))] };
}

let dragFrom = null;
overlay.addEventListener("pointerdown", (ev) => {
  if (!state.tool || state.tool.kind === "profile") return;
  overlay.setPointerCapture(ev.pointerId);
  dragFrom = toPicture(ev);
  if (state.tool.kind === "paint") dab(dragFrom, null);
});
overlay.addEventListener("pointermove", (ev) => {
  if (!state.tool || !dragFrom || state.tool.kind === "profile") return;
  const at = toPicture(ev);
  if (state.tool.kind === "rect" && state.tool.length === 4) {
    drawOverlay(rectPixels(dragFrom, at, 4));
  } else if (state.tool.kind === "paint") {
    dab(at, lastDab);
  }
});
overlay.addEventListener("pointerup", (ev) => {
  if (!state.tool || !dragFrom || state.tool.kind === "profile") return;
  const at = toPicture(ev);
  if (state.tool.kind === "rect") {
    const px = rectPixels(dragFrom, at, state.tool.length);
    const v = rectValue(px, state.tool.length);
    state.tool.txt.value = JSON.stringify(v);
    updateValue(state.selected, state.tool.param, v);
    drawOverlay();
    setParam(state.selected, state.tool.param, v);
  }
  dragFrom = null; lastDab = null;
});

let lastDab = null;  // the brush's previous point in this stroke: fast moves leave no gaps
function dab(pt, prev) {
  // pt, prev: points of the shown picture, whose size the painting need not have
  const [pw, ph] = pictureSize();
  const kx = paintCanvas.width / pw, ky = paintCanvas.height / ph;
  const at = [pt[0] * kx, pt[1] * ky];
  const r = +$("brush").value * kx;
  const c = paintCanvas.getContext("2d");
  c.globalCompositeOperation = $("erase").checked ? "destination-out" : "source-over";
  c.fillStyle = c.strokeStyle = "#fff";
  if (prev) {
    c.lineWidth = 2 * r; c.lineCap = "round";
    c.beginPath(); c.moveTo(prev[0] * kx, prev[1] * ky); c.lineTo(at[0], at[1]); c.stroke();
  } else {
    c.beginPath(); c.arc(at[0], at[1], r, 0, 2 * Math.PI); c.fill();
  }
  lastDab = pt;
  drawOverlay();
}

function paintTarget() {
  // what the #paint button paints for: the selected node's first input of type mask, or a
  // load_mask node's own file; null = a mask file only
  const n = nodeById(state.selected);
  if (!n) return null;
  if (n.type === "load_mask") return { node: n.id, port: null };
  const ins = maskInputs(n);
  return ins.length ? { node: n.id, port: ins[0].name } : null;
}

function targetText(t) { return t ? (t.port ? `${t.node}.${t.port}` : t.node) : "a mask file"; }

async function startFrom(t) {
  // the painting takes the size of the mask the target reads now (or, for an unconnected
  // input, of the node's other inputs), whatever picture it is painted on, and starts from
  // that mask, so that painting edits it (Clear starts afresh)
  const n = t && nodeById(t.node);
  const done = (from) => { $("paint-tools").dataset.from = from; $("paint-tools").dataset.ready = "1"; };
  if (!n) { done(""); return; }
  let src = null, isMask = false;
  if (!t.port) { src = { node: n.id, port: "mask" }; isMask = true; }
  else {
    const inp = n.inputs.find((i) => i.name === t.port);
    if (inp && inp.source) { src = inp.source; isMask = true; }
    else { const other = n.inputs.find((i) => i.source); src = other && other.source; }
  }
  if (!src) { done(""); return; }
  const q = new URLSearchParams({ node: src.node, port: src.port, after: state.change,
                                  size: 4096, token: TOKEN });
  try {
    const resp = await fetch(`/api/preview?${q}`);
    if (!resp.ok) { done(""); return; }
    const size = resp.headers.get("X-Relief-Size");
    const bmp = await createImageBitmap(await resp.blob());
    if (!state.tool || state.tool.kind !== "paint" || state.tool.target !== t) return;
    const [w, h] = size ? size.split(" ").map(Number) : [bmp.width, bmp.height];
    if (w !== paintCanvas.width || h !== paintCanvas.height) {
      const old = paintCanvas;  // strokes painted meanwhile, scaled to the new size
      paintCanvas = document.createElement("canvas");
      paintCanvas.width = w; paintCanvas.height = h;
      paintCanvas.getContext("2d").drawImage(old, 0, 0, w, h);
    }
    if (isMask) {
      const tmp = document.createElement("canvas");
      tmp.width = w; tmp.height = h;
      const tc = tmp.getContext("2d");
      tc.imageSmoothingEnabled = false;
      tc.drawImage(bmp, 0, 0, w, h);
      const px = tc.getImageData(0, 0, w, h);
      for (let i = 0; i < px.data.length; i += 4) {
        const on = px.data[i] > 127;
        px.data[i] = px.data[i + 1] = px.data[i + 2] = 255;
        px.data[i + 3] = on ? 255 : 0;
      }
      tc.putImageData(px, 0, 0);
      const c = paintCanvas.getContext("2d");
      c.globalCompositeOperation = "destination-over";  // beneath strokes already painted
      c.drawImage(tmp, 0, 0);
    }
    done(isMask ? `${src.node}.${src.port}` : "");
    drawOverlay();
  } catch (e) { done(""); /* the picture's size, an empty mask */ }
}

function togglePaint(target) {
  const same = state.tool && state.tool.kind === "paint" &&
    targetText(state.tool.target) === targetText(target);
  stopTool();
  if (same) return;
  const [w, h] = pictureSize();
  if (!w) return;
  paintCanvas = document.createElement("canvas");
  paintCanvas.width = w; paintCanvas.height = h;
  state.tool = { kind: "paint", target };
  $("paint").classList.add("on");
  if (target && target.port) {
    const b = document.querySelector(`button[data-paint="${CSS.escape(target.port)}"]`);
    if (b) b.classList.add("on");
  }
  $("paint-tools").hidden = false;
  $("paint-tools").dataset.from = "";  // set once the current mask is drawn in
  $("paint-tools").dataset.ready = "";
  $("paint-name").value = target ? `${target.port ? `${target.node}_${target.port}` : `${target.node}_painted`}.png` : "mask.png";
  overlay.classList.remove("idle");
  $("tool-hint").textContent = `paint ${targetText(target)} (white = painted)`;
  drawOverlay();
  startFrom(target);
}

$("paint").addEventListener("click", () => togglePaint(paintTarget()));
$("paint-clear").addEventListener("click", () => {
  if (paintCanvas) paintCanvas.getContext("2d").clearRect(0, 0, paintCanvas.width, paintCanvas.height);
  drawOverlay();
});
$("paint-save").addEventListener("click", async () => {
  if (!paintCanvas || !state.tool || state.tool.kind !== "paint") return;
  const target = state.tool.target;
  const name = $("paint-name").value.trim();
  const body = { name, png: paintCanvas.toDataURL("image/png") };
  if (target) { body.node = target.node; if (target.port) body.port = target.port; }
  try {
    const r = await api("POST", "/api/mask", body);
    if (r.change !== undefined) {
      state.change = Math.max(state.change, r.change);
      const how = r.added ? `new load_mask node ${r.node}` : `${r.node}.path`;
      say(`saved ${r.saved}; ${targetText(target)} reads it (${how})`, false, "msg-paint");
      await reloadGraph();
    } else {
      say(`saved ${r.saved} beside the recipe (no mask input to wire it to)`, false, "msg-paint");
    }
  } catch (e) { say(e.message, true, "msg-paint"); }
});

// -- buttons ------------------------------------------------------------------------------------
async function reloadGraph() {
  state.graph = await api("GET", "/api/graph");
  state.change = Math.max(state.change, state.graph.change);
  $("recipe-name").textContent = state.graph.recipe.name;
  $("recipe-file").textContent = state.graph.recipe.file;
  drawGraph();
  if (state.pinned && !nodeById(state.pinned)) state.pinned = null;
  if (state.selected && nodeById(state.selected)) select(state.selected);
  if (state.pinned) refreshPreview();
}

async function history(which) {
  try {
    const r = await api("POST", `/api/${which}`);
    state.change = Math.max(state.change, r.change);
    await reloadGraph();
    refreshPreview();
  } catch (e) { say(e.message, true, "msg-history"); }
}
$("undo").addEventListener("click", () => history("undo"));
$("redo").addEventListener("click", () => history("redo"));

function typing(el) {
  // a text field being edited keeps its own Ctrl+Z (the browser's undo of the typing)
  return el && ((el.tagName === "INPUT" && ["text", "number", "search"].includes(el.type)) ||
                el.tagName === "TEXTAREA") && el.value !== el.defaultValue;
}

// a value sent is no longer typing: Ctrl+Z then undoes the session's step
$("params").addEventListener("change", (ev) => {
  if (ev.target.tagName === "INPUT") ev.target.defaultValue = ev.target.value;
}, true);

function toggleShortcuts(on) {
  $("shortcuts").hidden = on === undefined ? !$("shortcuts").hidden : !on;
}

// shortcuts wherever the focus is (capture phase: before a slider or a field takes the key)
document.addEventListener("keydown", (ev) => {
  const mod = ev.ctrlKey || ev.metaKey;
  const key = ev.key.toLowerCase();
  if (mod && key === "s") { ev.preventDefault(); ev.stopPropagation(); save(); return; }
  if (mod && (key === "z" || key === "y")) {
    if (typing(ev.target)) return;
    ev.preventDefault(); ev.stopPropagation();
    history(ev.shiftKey || key === "y" ? "redo" : "undo");
    return;
  }
  const inText = ev.target && (ev.target.tagName === "TEXTAREA" ||
    (ev.target.tagName === "INPUT" && ["text", "number", "search"].includes(ev.target.type)));
  if (mod || ev.altKey || inText) return;
  if (ev.key === "?") { ev.preventDefault(); toggleShortcuts(); }
  else if (ev.key === "Escape") { toggleShortcuts(false); stopTool(); }
  else if (key === "f" && ev.target.tagName !== "SELECT") { ev.preventDefault(); fullScreen(); }
  else if (key === "h" && ev.target.tagName !== "SELECT") { ev.preventDefault(); $("hold").click(); }
}, true);
$("help").addEventListener("click", () => toggleShortcuts());
$("shortcuts-close").addEventListener("click", () => toggleShortcuts(false));

async function save() {
  // start-up --set values are session values: written only if the user says so
  const startup = (state.status && state.status.startup) || [];
  const body = {};
  if (startup.length) {
    body.startup = confirm(`The values given at start-up (${startup.join(", ")}) are session ` +
      "values.\n\nOK: write them into the recipe too.\nCancel: save without them (they stay " +
      "session values).");
  }
  try {
    const r = await api("POST", "/api/save", body);
    const kept = r.kept_out && r.kept_out.length ? `; not written (session values): ${r.kept_out.join(", ")}` :
      (r.startup && r.startup.length ? `; with the start-up values ${r.startup.join(", ")}` : "");
    await reloadGraph();
    say(`saved ${r.saved}${kept}`, false, "msg-save");
  } catch (e) { say(e.message, true, "msg-save"); }
}
$("save").addEventListener("click", save);
$("save-as").addEventListener("click", async () => {
  const name = prompt("Save as (a file name in the recipe's folder):", `${state.graph.recipe.name}-tuned.yaml`);
  if (!name) return;
  const startup = (state.status && state.status.startup) || [];
  const body = { path: name };
  if (startup.length) body.startup = confirm(`Write the start-up values (${startup.join(", ")}) into ${name} too?`);
  try {
    const r = await api("POST", "/api/save", body);
    await reloadGraph();
    say(`saved ${r.saved}`, false, "msg-save");
  } catch (e) { say(e.message, true, "msg-save"); }
});
$("export").addEventListener("click", async () => {
  say("exporting…", false, "msg-export", { keep: true });
  try {
    const r = await api("POST", "/api/export");
    const nodes = [document.createTextNode(`wrote in ${r.out}: `)];
    for (const f of r.files || []) {
      const a = document.createElement("a");
      a.href = f.url; a.download = f.name.split("/").pop(); a.textContent = f.name;
      a.title = `${f.bytes} bytes: download`;
      nodes.push(a);
    }
    say(`wrote ${Object.keys(r.outputs).join(", ")} in ${r.out}`, false, "msg-export", { nodes });
  } catch (e) { say(e.message, true, "msg-export"); }
});
$("port").addEventListener("change", () => { showLight(); refreshPreview(); });
$("pin").addEventListener("click", () => {
  state.pinned = state.pinned ? null : state.selected;
  $("pin").classList.toggle("on", !!state.pinned);
  $("pin").textContent = state.pinned ? `Pinned: ${state.pinned}` : "Pin";
  if (!state.pinned) { fillPorts(nodeById(state.selected)); refreshPreview(); }
});
function showLightNumbers() {
  $("azimuth-out").textContent = `${$("azimuth").value}°`;
  $("elevation-out").textContent = `${$("elevation").value}°`;
}
for (const id of ["azimuth", "elevation"]) {
  $(id).addEventListener("input", () => {
    showLightNumbers();
    if (state.view === "3d") { if (window.relief3d) window.relief3d.light(); }
    else refreshPreview();
  });
}
$("view-2d").addEventListener("click", () => { state.view = "2d"; refreshPreview(); });
$("view-3d").addEventListener("click", () => { state.view = "3d"; refreshPreview(); });
$("shading").addEventListener("change", () => { if (window.relief3d) window.relief3d.shading(); });
function fullScreen() {
  if (document.fullscreenElement) document.exitFullscreen();
  else $("stage").requestFullscreen().catch(() => {});
}
$("full").addEventListener("click", fullScreen);

async function loadPresets() {
  try {
    const r = await api("GET", "/api/presets");
    const sel = $("preset");
    for (const p of r.presets) {
      if (!p.applies.length) continue;
      const o = document.createElement("option");
      o.value = p.name; o.textContent = p.name; o.title = `${p.description} (sets ${p.applies.join(", ")})`;
      sel.appendChild(o);
    }
  } catch (e) { /* no presets: the picker stays empty */ }
}
$("preset").addEventListener("change", async () => {
  const name = $("preset").value;
  if (!name) return;
  try {
    const r = await api("POST", "/api/preset", { name });
    state.change = Math.max(state.change, r.change);
    await reloadGraph();
    refreshPreview();
    say(`preset ${name}: set ${r.set.join(", ")}`, false, "msg-preset");
  } catch (e) { say(e.message, true, "msg-preset"); }
  $("preset").value = "";
});

// -- progress: server-sent events ---------------------------------------------------------------
function listen() {
  const es = new EventSource(`/api/events?token=${encodeURIComponent(TOKEN)}`);
  es.onmessage = (ev) => {
    state.status = JSON.parse(ev.data);
    state.change = Math.max(state.change, state.status.change);
    // while a preview is pending and not yet shown as computing, the status waits for the
    // picture and is drawn in its frame
    if (state.previewBusy && !state.busyShown) { statusHeld = true; return; }
    paintStatus();
  };
}

(async function start() {
  try {
    await reloadGraph();
    const shown = state.graph.outputs.map((o) => o.ref.split(".")[0]);
    const first = state.graph.nodes.find((n) => n.type === "shade") ||
      state.graph.nodes.find((n) => shown.includes(n.id) && n.outputs[0].type !== "mesh") ||
      state.graph.nodes[state.graph.nodes.length - 1];
    select(first.id);
    listen();
    showLightNumbers();
    loadPresets();
  } catch (e) { say(e.message, true); }
})();
