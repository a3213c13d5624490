// auvplan live page: load a case, edit it, POST /plan, draw and animate the plan.
// Plain JS and SVG; obstacle positions come from the server (POST /obstacles), which
// evaluates the motion laws with the same allow-list parser the planner uses, and so does a
// water current's field (POST /current), drawn as arrows on a coarse grid at the shown time.
"use strict";

const SVGNS = "http://www.w3.org/2000/svg";
const W = 800;
const H = 600;
const MARGIN = 36;
const MARK_FRACTIONS = [0.25, 0.5, 0.75, 1.0];
const MARK_SHAPES = ["circle", "square", "triangle", "diamond"];
const VEHICLE_COLOR = "#1f3b73";
const COLORS = ["#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22"];
const INPUT_COLORS = { X: "#1f77b4", Y: "#ff7f0e", Z: "#2ca02c" };
const CURRENT_COLOR = "#3a7fb8";
const CURRENT_ARROWS = 16; // arrows along the longer side of the scene
const ARROW_FILL = 0.85; // the fastest arrow's length as a fraction of a grid cell
const CURRENT_FRAMES = 101; // times over [0, T] at which an unsteady field is sampled

const $ = (id) => document.getElementById(id);

const state = {
  request: null, // the body that was planned
  plan: null, // the /plan response
  fleet: null, // a fleet's answer as drawn (fleet.js), instead of a plan
  obstacles: null, // the /obstacles response at dense uniform times
  zones: [], // the /zones response's zones and region (static, in the plan's plane)
  current: null, // the /current response on the scene's grid (null in still water)
  T: 0,
  t: 0,
  playing: false,
  lastFrame: null,
  toScreen: null,
  dynamic: null, // the animated SVG elements
};

// ------------------------------------------------------------------ small helpers

// fetch with the API key of this tab (a service with keys answers 401 without one: the
// page asks for it once and keeps it in sessionStorage, for this tab only)
async function api(url, options = {}) {
  const send = () => {
    const key = sessionStorage.getItem("auvplanKey");
    const headers = { ...(options.headers || {}) };
    if (key) headers.Authorization = "Bearer " + key;
    return fetch(url, { ...options, headers });
  };
  let resp = await send();
  if (resp.status === 401) {
    const key = window.prompt("This service needs an API key:");
    if (key) {
      sessionStorage.setItem("auvplanKey", key.trim());
      resp = await send();
    }
  }
  return resp;
}

function el(name, attrs, parent) {
  const node = document.createElementNS(SVGNS, name);
  for (const [k, v] of Object.entries(attrs || {})) node.setAttribute(k, String(v));
  if (parent) parent.appendChild(node);
  return node;
}

function html(tag, text, cls) {
  const node = document.createElement(tag);
  if (text !== undefined && text !== null) node.textContent = String(text);
  if (cls) node.className = cls;
  return node;
}

function fmt(value, digits = 4) {
  if (value === null || value === undefined || Number.isNaN(value)) return "n/a";
  const a = Math.abs(value);
  if (a !== 0 && (a >= 1e6 || a < 1e-3)) return value.toExponential(digits - 1);
  return Number(value.toPrecision(digits)).toString();
}

// value of uniformly sampled series `vs` over [0, T] at time t (linear between samples)
function sampleAt(vs, T, t) {
  const n = vs.length;
  if (n === 1 || T <= 0) return vs[0];
  const s = Math.min(Math.max(t / T, 0), 1) * (n - 1);
  const i = Math.min(Math.floor(s), n - 2);
  const f = s - i;
  return vs[i] * (1 - f) + vs[i + 1] * f;
}

function niceStep(span, lines) {
  const raw = span / lines;
  const p = Math.pow(10, Math.floor(Math.log10(raw)));
  for (const m of [1, 2, 5, 10]) if (m * p >= raw) return m * p;
  return 10 * p;
}

// ------------------------------------------------------------------ errors

function showError(problem) {
  const box = $("error");
  box.replaceChildren();
  box.appendChild(html("h3", `${problem.status ? problem.status + " " : ""}${problem.title || "Error"}`));
  if (problem.detail) box.appendChild(html("div", problem.detail));
  const errors = Array.isArray(problem.errors) ? problem.errors : [];
  const repeated = errors.length === 1 && String(problem.detail || "").includes(errors[0].msg || "");
  if (errors.length && !repeated) {
    const ul = html("ul");
    for (const e of errors) {
      const li = html("li");
      li.appendChild(html("code", e.loc || "body"));
      li.appendChild(document.createTextNode(" " + (e.msg || "")));
      ul.appendChild(li);
    }
    box.appendChild(ul);
  }
  box.hidden = false;
}

function clearError() {
  $("error").hidden = true;
  $("error").replaceChildren();
}

async function problemOf(resp) {
  const text = await resp.text();
  try {
    const body = JSON.parse(text);
    if (body && typeof body === "object") return body;
  } catch (_) {
    // not JSON: shown as text below
  }
  return { status: resp.status, title: resp.statusText || "Error", detail: text.slice(0, 2000) };
}

// ------------------------------------------------------------------ scenario editor

async function loadExamples() {
  const resp = await api("/examples");
  if (!resp.ok) {
    showError(await problemOf(resp));
    return;
  }
  const { examples } = await resp.json();
  const select = $("example");
  select.replaceChildren();
  for (const ex of examples) {
    const option = html("option", `${ex.name}: ${ex.summary}`);
    option.value = ex.name;
    select.appendChild(option);
  }
  if (examples.length) await loadExample(examples[0].name);
}

async function loadExample(name) {
  clearError();
  const resp = await api("/examples/" + encodeURIComponent(name));
  if (!resp.ok) {
    showError(await problemOf(resp));
    return;
  }
  const body = await resp.json();
  $("scenario").value = JSON.stringify(body, null, 2);
  if (body.method && [...$("method").options].some((o) => o.value === body.method)) {
    $("method").value = body.method;
  } else if (body.vehicles) {
    $("method").value = "collocation"; // a fleet's vehicles are planned by collocation
  }
  $("nodes").value = "";
}

function readRequest() {
  let body;
  try {
    body = JSON.parse($("scenario").value);
  } catch (e) {
    throw { title: "The scenario is not valid JSON", detail: e.message };
  }
  if (!body || typeof body !== "object" || Array.isArray(body)) {
    throw { title: "The scenario must be a JSON object", detail: "a POST /plan request body" };
  }
  body.method = $("method").value;
  const nodes = $("nodes").value.trim();
  if (nodes) body.options = Object.assign({}, body.options, { nodes: Number(nodes) });
  return body;
}

// ------------------------------------------------------------------ planning

// A failed request leaves no plan on screen: the last one is not this request's answer.
function forgetPlan() {
  pause();
  state.plan = null;
  state.fleet = null;
  state.request = null;
  state.current = null;
  $("scene").replaceChildren();
  $("inputs").replaceChildren();
  $("summary").replaceChildren(html("p", "no plan: the last request failed (see the error)"));
  $("readout").textContent = "";
  for (const id of ["play", "slider", "picture"]) $(id).disabled = true;
}

async function plan() {
  clearError();
  let body;
  try {
    body = readRequest();
  } catch (problem) {
    showError(problem);
    return;
  }
  const button = $("plan");
  button.disabled = true;
  const started = performance.now();
  const timer = setInterval(() => {
    $("busy").textContent = `planning... ${((performance.now() - started) / 1000).toFixed(1)} s`;
  }, 100);
  try {
    const resp = await api("/plan", {
      method: "POST",
      headers: { "content-type": "application/json" },
      body: JSON.stringify(body),
    });
    if (!resp.ok) {
      forgetPlan();
      showError(await problemOf(resp));
      return;
    }
    const result = await resp.json();
    if (Array.isArray(body.vehicles) && Array.isArray(result.vehicles)) { // a fleet (fleet.js)
      if (await showFleet(body, result)) {
        $("busy").textContent = `planned in ${((performance.now() - started) / 1000).toFixed(1)} s`;
      }
      return;
    }
    if (!result.trajectory.t.length) {  // the service's backstop: no plan came in time
      forgetPlan();
      showError({ title: `No plan (${result.status})`, detail: result.message });
      return;
    }
    // a free arrival time: the chosen T is the answer's
    const T = Number(result.horizon ?? body.horizon);
    const obstacles = await obstaclePaths(body.obstacles || [], T,
      (body.options || {}).uncertainty_factor, { contacts: body.contacts, frame: body.frame });
    if (!obstacles) return;
    const zones = await zoneRings(body);
    if (!zones) return;
    state.zones = zones;
    state.request = body;
    state.plan = result;
    state.fleet = null;
    state.obstacles = obstacles;
    state.T = T;
    state.t = 0;
    state.current = body.current ? await currentField(body.current, computeView(), T) : null;
    pause();
    drawScene();
    drawInputs();
    showResults();
    $("play").disabled = false;
    $("slider").disabled = false;
    $("picture").disabled = false;
    setTime(0);
    $("busy").textContent = `planned in ${((performance.now() - started) / 1000).toFixed(1)} s`;
  } catch (e) {
    forgetPlan();
    showError({ title: "Request failed", detail: String(e) });
  } finally {
    clearInterval(timer);
    button.disabled = false;
    if ($("busy").textContent.startsWith("planning")) $("busy").textContent = "";
  }
}

// a track's samples within [0, T], as small dots on its interpolated path
function drawTrackSamples(svg, ob, T, v, color) {
  const track = ob && ob.track;
  if (!track) return;
  track.t.forEach((t, i) => {
    if (t < 0 || t > T) return;
    el("circle", { cx: v.x(track.x[i]), cy: v.y(track.y[i]), r: 1.8, fill: color,
      "fill-opacity": 0.8, class: "track-sample" }, svg);
  });
}

// dense uniform times (T/4 multiples included exactly) for smooth obstacle paths
async function obstaclePaths(obstacles, T, factor, chart = {}) {
  const quarters = Math.min(5000, Math.max(500, Math.ceil(T / 0.01)));
  const n = 4 * quarters + 1;
  const times = Array.from({ length: n }, (_, i) => (T * i) / (n - 1));
  // laws, or a sampled track (the server interpolates it as the planner does)
  const laws = obstacles.map((o) => (o.track
    ? { name: o.name, track: o.track, clearance: o.clearance }
    : { name: o.name, x: o.x, y: o.y, clearance: o.clearance }));
  const body = { obstacles: laws, times };
  if (typeof factor === "number") body.uncertainty_factor = factor;
  // AIS contacts come back after the obstacles, as the tracks /plan makes of them
  if ((chart.contacts || []).length) {
    body.contacts = chart.contacts;
    body.frame = chart.frame ?? null;
  }
  const resp = await api("/obstacles", {
    method: "POST",
    headers: { "content-type": "application/json" },
    body: JSON.stringify(body),
  });
  if (!resp.ok) {
    showError(await problemOf(resp));
    return null;
  }
  return resp.json();
}

// the request's zones and region in the plan's plane (the server maps a chart's [lon, lat]
// into it); [] without any, null if it cannot (the error is shown)
async function zoneRings(body) {
  if (!(body.zones || []).length && !body.region) return [];
  const resp = await api("/zones", {
    method: "POST",
    headers: { "content-type": "application/json" },
    body: JSON.stringify({ frame: body.frame ?? null, zones: body.zones || [],
      region: body.region ?? null }),
  });
  if (!resp.ok) {
    showError(await problemOf(resp));
    return null;
  }
  return (await resp.json()).zones;
}

// zones filled (holes cut out) and the region's edge dashed: they stand still at every time
function drawZones(svg, v) {
  for (const z of state.zones) {
    const d = z.rings.map((r) => pathData(r.x, r.y, v) + " Z").join(" ");
    if (z.outline_only) {
      el("path", { d, class: "region", fill: "none", stroke: "#555", "stroke-width": 1.2,
        "stroke-dasharray": "8 4 2 4" }, svg);
    } else {
      el("path", { d, class: "zone", fill: "#8a8a8a", "fill-opacity": 0.55,
        "fill-rule": "evenodd", stroke: "#444", "stroke-width": 0.8 }, svg);
    }
  }
}

// the current's velocity at the centres of a grid over the scene, at times over [0, T] (the
// server answers a steady field at t = 0 only); null if it cannot (the error is shown)
async function currentField(current, v, T) {
  const { x0, x1, y0, y1 } = v.world;
  const cell = Math.max(x1 - x0, y1 - y0) / CURRENT_ARROWS;
  const nx = Math.max(1, Math.round((x1 - x0) / cell));
  const ny = Math.max(1, Math.round((y1 - y0) / cell));
  const x = Array.from({ length: nx }, (_, i) => x0 + ((i + 0.5) * (x1 - x0)) / nx);
  const y = Array.from({ length: ny }, (_, j) => y0 + ((j + 0.5) * (y1 - y0)) / ny);
  const times = Array.from({ length: CURRENT_FRAMES }, (_, k) => (T * k) / (CURRENT_FRAMES - 1));
  const resp = await api("/current", {
    method: "POST",
    headers: { "content-type": "application/json" },
    // a forecast's or a grid's field is cut to the plan it belongs to
    body: JSON.stringify(
      current.dataset || current.grid
        ? { current, x, y, times, request: planShaped(state.request) }
        : { current, x, y, times },
    ),
  });
  if (!resp.ok) {
    showError(await problemOf(resp));
    return null;
  }
  const field = await resp.json();
  field.cell = Math.min((x1 - x0) / nx, (y1 - y0) / ny);
  return field;
}

async function picture() {
  if (!state.request) return;
  clearError();
  $("picture").disabled = true;
  try {
    const resp = await api("/plot?format=png", {
      method: "POST",
      headers: { "content-type": "application/json" },
      body: JSON.stringify(state.request),
    });
    if (!resp.ok) {
      showError(await problemOf(resp));
      return;
    }
    const url = URL.createObjectURL(await resp.blob());
    window.open(url, "_blank");
  } finally {
    $("picture").disabled = false;
  }
}

// ------------------------------------------------------------------ the scene

// the scene's view of a trajectory's points (a plan's, or a box about a fleet's paths) and
// the obstacles near them, padded by the obstacles' clearance or `extraPad` (m)
function computeView(traj = state.plan.trajectory, extraPad = 0) {
  const obs = state.obstacles.obstacles;
  const pad = Math.max(1, extraPad, ...obs.map((o) => o.clearance || 0));
  let x0 = Math.min(...traj.x) - pad;
  let x1 = Math.max(...traj.x) + pad;
  let y0 = Math.min(...traj.y) - pad;
  let y1 = Math.max(...traj.y) + pad;
  // take in obstacle path points up to half the box further out (not ones that fly away)
  const wx = x1 - x0;
  const wy = y1 - y0;
  const [ox0, ox1, oy0, oy1] = [x0 - wx / 2, x1 + wx / 2, y0 - wy / 2, y1 + wy / 2];
  for (const o of obs) {
    for (let i = 0; i < o.x.length; i++) {
      const x = o.x[i];
      const y = o.y[i];
      if (x >= ox0 && x <= ox1 && y >= oy0 && y <= oy1) {
        x0 = Math.min(x0, x);
        x1 = Math.max(x1, x);
        y0 = Math.min(y0, y);
        y1 = Math.max(y1, y);
      }
    }
  }
  // the keep-out circles drawn at the marked times fit in the view too (not clipped)
  for (const o of obs) {
    const n = o.x.length;
    if (!o.clearance || !n) continue;
    for (const f of MARK_FRACTIONS) {
      const i = Math.round(f * (n - 1));
      const [x, y] = [o.x[i], o.y[i]];
      if (x >= ox0 && x <= ox1 && y >= oy0 && y <= oy1) {
        x0 = Math.min(x0, x - o.clearance);
        x1 = Math.max(x1, x + o.clearance);
        y0 = Math.min(y0, y - o.clearance);
        y1 = Math.max(y1, y + o.clearance);
      }
    }
  }
  const s = Math.min((W - 2 * MARGIN) / (x1 - x0), (H - 2 * MARGIN) / (y1 - y0));
  const cx = (x0 + x1) / 2;
  const cy = (y0 + y1) / 2;
  return {
    s,
    x: (x) => W / 2 + (x - cx) * s,
    y: (y) => H / 2 - (y - cy) * s,
    world: { x0: cx - W / 2 / s, x1: cx + W / 2 / s, y0: cy - H / 2 / s, y1: cy + H / 2 / s },
  };
}

// Whether a label at (x, y) keeps clear of the labels placed so far (about a label's size in
// px); if so it is recorded as placed.
function freeSpot(placed, x, y) {
  if (placed.some(([px, py]) => Math.abs(px - x) < 44 && Math.abs(py - y) < 13)) return false;
  placed.push([x, y]);
  return true;
}

function pathData(xs, ys, v) {
  const parts = [];
  for (let i = 0; i < xs.length; i++) {
    parts.push(`${i ? "L" : "M"}${v.x(xs[i]).toFixed(2)},${v.y(ys[i]).toFixed(2)}`);
  }
  return parts.join(" ");
}

function marker(shape, cx, cy, size, attrs, parent) {
  if (shape === "circle") return el("circle", { cx, cy, r: size, ...attrs }, parent);
  if (shape === "square") {
    return el("rect", { x: cx - size, y: cy - size, width: 2 * size, height: 2 * size, ...attrs }, parent);
  }
  const pts = shape === "triangle"
    ? [[0, -1.25], [1.1, 0.75], [-1.1, 0.75]]
    : [[0, -1.3], [1.1, 0], [0, 1.3], [-1.1, 0]];
  const points = pts.map(([a, b]) => `${cx + a * size},${cy + b * size}`).join(" ");
  return el("polygon", { points, ...attrs }, parent);
}

function drawGrid(svg, v) {
  const g = el("g", { class: "grid" }, svg);
  const { x0, x1, y0, y1 } = v.world;
  const step = niceStep(Math.max(x1 - x0, y1 - y0), 10);
  for (let x = Math.ceil(x0 / step) * step; x <= x1; x += step) {
    el("line", { x1: v.x(x), x2: v.x(x), y1: 0, y2: H }, g);
    el("text", { x: v.x(x) + 2, y: H - 4 }, g).textContent = `${fmt(x, 3)}`;
  }
  for (let y = Math.ceil(y0 / step) * step; y <= y1; y += step) {
    el("line", { x1: 0, x2: W, y1: v.y(y), y2: v.y(y) }, g);
    el("text", { x: 3, y: v.y(y) - 3 }, g).textContent = `${fmt(y, 3)}`;
  }
  el("text", { x: W - 40, y: H - 18 }, g).textContent = "x (m)";
  el("text", { x: 40, y: 14 }, g).textContent = "y (m)";
}

// the rules of the road's keep-outs (the answer's colregs): a polygon in the vessel's frame
// (x ahead, y to starboard), moved with the vessel and turned to its course, drawn dotted at
// the marked times and moving with the slider
function keepOutPath(rule, t, T, v) {
  const o = rule.obstacle;
  const n = o.t.length;
  const i = Math.min(Math.max(Math.round((t / T) * (n - 1)), 0), n - 1);
  const a = Math.max(i - 1, 0);
  const b = Math.min(i + 1, n - 1);
  const dx = o.x[b] - o.x[a];
  const dy = o.y[b] - o.y[a];
  const theta = dx || dy ? Math.atan2(dy, dx) : 0;
  const c = Math.cos(theta);
  const s = Math.sin(theta);
  const ox = sampleAt(o.x, T, t);
  const oy = sampleAt(o.y, T, t);
  const p = rule.polygon;
  const xs = p.x.map((x, k) => ox + c * x - s * p.y[k]);
  const ys = p.x.map((x, k) => oy + s * x + c * p.y[k]);
  return pathData(xs, ys, v) + " Z";
}

function drawRuleKeepOuts(svg, v, obs, marks) {
  const T = state.T;
  const out = [];
  for (const entry of state.plan.colregs || []) {
    const k = obs.findIndex((o) => o.name === entry.name);
    if (k < 0 || !entry.keep_out_polygon) continue;
    const rule = { obstacle: { ...obs[k], t: state.obstacles.t }, polygon: entry.keep_out_polygon };
    for (const t of marks) {
      el("path", { d: keepOutPath(rule, t, T, v), class: "rule-keep-out", fill: "#d62728",
        "fill-opacity": 0.05, stroke: "#d62728", "stroke-dasharray": "2 3", "stroke-width": 1 }, svg);
    }
    rule.path = el("path", { d: keepOutPath(rule, 0, T, v), class: "rule-keep-out-now",
      fill: "#d62728", "fill-opacity": 0.15, stroke: "#d62728", "stroke-width": 1.5 }, svg);
    out.push(rule);
  }
  return out;
}

// each obstacle's path, and its keep-out circle and marker at the marked times (once for a
// static one); a time label only where it keeps clear of those `placed` before it
function drawObstacles(svg, v, obs, T, placed) {
  const n = state.obstacles.t.length;
  const marks = MARK_FRACTIONS.map((f) => f * T);
  obs.forEach((o, k) => {
    const color = COLORS[k % COLORS.length];
    el("path", { d: pathData(o.x, o.y, v), class: "obstacle-path", fill: "none", stroke: color,
      "stroke-width": 1, "stroke-opacity": 0.55 }, svg);
    drawTrackSamples(svg, (state.request.obstacles || [])[k], T, v, color);
    // an uncertain track's keep-out widens in time (radius per time): never drawn once only
    const isStatic = !o.radius && o.x.every((x) => x === o.x[0]) && o.y.every((y) => y === o.y[0]);
    MARK_FRACTIONS.forEach((f, j) => {
      if (isStatic && j > 0) return;
      const i = Math.round(f * (n - 1));
      const cx = v.x(o.x[i]);
      const cy = v.y(o.y[i]);
      if (o.clearance) {
        const r = o.radius ? o.radius[i] : o.clearance;
        el("circle", { cx, cy, r: r * v.s, fill: color, "fill-opacity": 0.05, stroke: color,
          "stroke-dasharray": "5 4", "stroke-width": 1 }, svg);
      }
      marker(isStatic ? "circle" : MARK_SHAPES[j], cx, cy, 4.5, { fill: "#fff", stroke: color, "stroke-width": 1.6 }, svg);
      if (freeSpot(placed, cx + 6, cy + 14)) {
        el("text", { x: cx + 6, y: cy + 14, fill: color, "font-size": 11 }, svg).textContent =
          isStatic ? `${o.name} (static)` : `${fmt(marks[j], 3)} s`;
      }
    });
  });
}

// the obstacles' moving parts (placed by moveObstacles): a centre, a name and a keep-out
function drawObstaclesNow(svg, v, obs) {
  return obs.map((o, k) => {
    const color = COLORS[k % COLORS.length];
    const g = el("g", { class: "obstacle-now" }, svg);
    const zone = o.clearance
      ? el("circle", { r: o.clearance * v.s, fill: color, "fill-opacity": 0.18, stroke: color, "stroke-width": 2 }, g)
      : null;
    const centre = el("circle", { r: 5, fill: color }, g);
    const label = el("text", { "font-size": 12, fill: color, "font-weight": 600 }, g);
    label.textContent = o.name;
    return { zone, centre, label, color };
  });
}

function drawScene() {
  const svg = $("scene");
  svg.replaceChildren();
  const v = computeView();
  state.toScreen = v;
  const { trajectory: traj } = state.plan;
  const obs = state.obstacles.obstacles;
  const T = state.T;
  drawGrid(svg, v);
  drawZones(svg, v);
  const arrows = drawCurrent(svg, v);

  // obstacle paths, and keep-out circles at the marked times
  const marks = MARK_FRACTIONS.map((f) => f * T);
  // time labels: the vehicle's come first; an obstacle's that would overlap one is left out
  const placed = MARK_FRACTIONS.map((f) => [
    v.x(sampleAt(traj.x, T, f * T)) + 7,
    v.y(sampleAt(traj.y, T, f * T)) - 7,
  ]);
  drawObstacles(svg, v, obs, T, placed);

  const ruled = drawRuleKeepOuts(svg, v, obs, marks);

  // the vehicle path and its positions at the marked times
  el("path", { id: "vehicle-path", d: pathData(traj.x, traj.y, v), fill: "none", stroke: VEHICLE_COLOR,
    "stroke-width": 2.5, "stroke-linejoin": "round" }, svg);
  MARK_FRACTIONS.forEach((f, j) => {
    const t = f * T;
    const cx = v.x(sampleAt(traj.x, T, t));
    const cy = v.y(sampleAt(traj.y, T, t));
    marker(MARK_SHAPES[j], cx, cy, 5, { fill: VEHICLE_COLOR }, svg);
    el("text", { x: cx + 7, y: cy - 7, fill: VEHICLE_COLOR, "font-size": 12, "font-weight": 600 }, svg)
      .textContent = `${fmt(t, 3)} s`;
  });
  const req = state.request;
  // a chart position (lat, lon) is drawn where the plan starts and ends, in its plane
  const last = traj.x.length - 1;
  const ends = [[req.start, "start", 0], [req.goal, "goal", last]];
  for (const [p, label, i] of ends) {
    const cx = v.x(p.x ?? traj.x[i]);
    const cy = v.y(p.y ?? traj.y[i]);
    marker("diamond", cx, cy, 6, { fill: "#000" }, svg);
    el("text", { x: cx - 14, y: cy + 20, "font-size": 12 }, svg).textContent = label;
  }

  // the moving parts
  const dynamic = { obstacles: drawObstaclesNow(svg, v, obs), vehicle: null, arrows, ruled };
  const vg = el("g", { id: "vehicle-now" }, svg);
  el("polygon", { points: "14,0 -9,-7 -5,0 -9,7", fill: "#ffb000", stroke: "#000", "stroke-width": 1.2 }, vg);
  dynamic.vehicle = vg;
  state.dynamic = dynamic;
  drawLegend(svg, obs);
}

// the largest 1, 2 or 5 times a power of ten not above `speed` (> 0), for the key arrow
function niceSpeed(speed) {
  const p = Math.pow(10, Math.floor(Math.log10(speed)));
  return [5, 2, 1].map((m) => m * p).find((u) => u <= speed * (1 + 1e-12)) || p;
}

// an arrow centred on (cx, cy) px, (dx, dy) px long, as path data (a shaft and a head)
function arrowPath(cx, cy, dx, dy) {
  const len = Math.hypot(dx, dy);
  if (!(len > 0.5)) return "";
  const [ux, uy] = [dx / len, dy / len];
  const [tx, ty] = [cx + dx / 2, cy + dy / 2];
  const head = Math.min(6, 0.35 * len);
  const [bx, by] = [tx - ux * head, ty - uy * head];
  const [px, py] = [-uy * head * 0.5, ux * head * 0.5];
  const f = (a) => a.toFixed(1);
  return `M${f(cx - dx / 2)},${f(cy - dy / 2)} L${f(tx)},${f(ty)} ` +
    `M${f(bx + px)},${f(by + py)} L${f(tx)},${f(ty)} L${f(bx - px)},${f(by - py)}`;
}

// the current's arrows beneath everything (their geometry set by setTime), and a key arrow;
// the arrows' scale is fixed over the horizon: the fastest sample is ARROW_FILL of a cell
function drawCurrent(svg, v) {
  const field = state.current;
  if (!field || !(field.max_speed > 0)) return null;
  for (const r of field.land || []) { // a forecast's land (it stands still)
    el("path", { d: pathData(r.x, r.y, v) + " Z", class: "land", fill: "#b08d57",
      "fill-opacity": 0.7, stroke: "#6b5430", "stroke-width": 0.8 }, svg);
  }
  const g = el("g", { id: "current", stroke: CURRENT_COLOR, "stroke-opacity": 0.55,
    "stroke-width": 1.3, fill: "none" }, svg);
  const paths = [];
  for (let j = 0; j < field.y.length; j++) {
    for (let i = 0; i < field.x.length; i++) {
      paths.push(el("path", { class: "current-arrow" }, g));
    }
  }
  const pxPerSpeed = (ARROW_FILL * field.cell * v.s) / field.max_speed;
  const key = niceSpeed(field.max_speed);
  const kg = el("g", { id: "current-key" }, svg);
  const kl = key * pxPerSpeed;
  el("rect", { x: 44, y: H - 52, width: kl + 118, height: 22, fill: "#fff", "fill-opacity": 0.85,
    stroke: "#ccd" }, kg);
  el("path", { d: arrowPath(54 + kl / 2, H - 41, kl, 0), stroke: CURRENT_COLOR, "stroke-width": 1.6,
    fill: "none" }, kg);
  el("text", { x: 62 + kl, y: H - 37, "font-size": 12, fill: "#333" }, kg).textContent =
    `current ${fmt(key, 3)} m/s`;
  return { field, paths, pxPerSpeed, frame: null };
}

// the arrows at time t: the field's frames linearly interpolated (one frame if steady)
function setCurrent(arrows, t) {
  const { field, paths, pxPerSpeed } = arrows;
  const n = field.t.length;
  const s = n === 1 || state.T <= 0 ? 0 : Math.min(Math.max(t / state.T, 0), 1) * (n - 1);
  const k = Math.min(Math.floor(s), Math.max(n - 2, 0));
  const f = n === 1 ? 0 : s - k;
  if (arrows.frame === s) return;
  arrows.frame = s;
  const v = state.toScreen;
  const nx = field.x.length;
  paths.forEach((p, m) => {
    const at = (vs) => (n === 1 ? vs[0][m] : (vs[k][m] === null || vs[k + 1][m] === null
      ? null : vs[k][m] * (1 - f) + vs[k + 1][m] * f));
    const [ux, uy] = [at(field.vx), at(field.vy)];
    const [cx, cy] = [v.x(field.x[m % nx]), v.y(field.y[Math.floor(m / nx)])];
    p.setAttribute("d", ux === null || uy === null ? "" : arrowPath(cx, cy, ux * pxPerSpeed, -uy * pxPerSpeed));
  });
}

function drawLegend(svg, obs, vehicles = [["vehicle", VEHICLE_COLOR]]) {
  const g = el("g", { class: "legend" }, svg);
  const rows = [...vehicles, ...obs.map((o, k) => [
    `${o.name}${o.clearance ? ` (a = ${fmt(o.clearance, 3)} m)` : ""}`, COLORS[k % COLORS.length]])];
  const width = 170;
  el("rect", { x: W - width - 8, y: 8, width, height: 10 + rows.length * 17 + 17, fill: "#fff",
    "fill-opacity": 0.85, stroke: "#ccd" }, g);
  rows.forEach(([text, color], i) => {
    const y = 24 + i * 17;
    el("line", { x1: W - width, x2: W - width + 18, y1: y - 4, y2: y - 4, stroke: color, "stroke-width": 3 }, g);
    el("text", { x: W - width + 24, y }, g).textContent = text;
  });
  const y = 24 + rows.length * 17;
  MARK_SHAPES.forEach((shape, j) => {
    marker(shape, W - width + 6 + j * 40, y - 4, 4, { fill: "#555" }, g);
    el("text", { x: W - width + 13 + j * 40, y }, g).textContent = ["T/4", "T/2", "3T/4", "T"][j];
  });
}

// the obstacles at time t; `distanceOf(ox, oy)` is the distance (m) that is compared with an
// obstacle's clearance (to the vehicle, or to the nearest vehicle of a fleet). The readout's notes.
function moveObstacles(t, distanceOf) {
  const T = state.T;
  const v = state.toScreen;
  const notes = [];
  state.obstacles.obstacles.forEach((o, k) => {
    const ox = sampleAt(o.x, T, t);
    const oy = sampleAt(o.y, T, t);
    const d = state.dynamic.obstacles[k];
    const sx = v.x(ox).toFixed(2);
    const sy = v.y(oy).toFixed(2);
    d.centre.setAttribute("cx", sx);
    d.centre.setAttribute("cy", sy);
    d.label.setAttribute("x", (v.x(ox) + 8).toFixed(2));
    d.label.setAttribute("y", (v.y(oy) - 8).toFixed(2));
    const dist = distanceOf(ox, oy);
    const inside = o.clearance && dist < o.clearance * (1 - 1e-6);
    if (d.zone) {
      d.zone.setAttribute("cx", sx);
      d.zone.setAttribute("cy", sy);
      d.zone.setAttribute("stroke", inside ? "#b00020" : d.color);
      d.zone.setAttribute("stroke-width", inside ? 4 : 2);
    }
    notes.push({ text: `${o.name}: ${dist.toFixed(2)} m${o.clearance ? ` (a = ${fmt(o.clearance, 3)})` : ""}`, inside });
  });
  return notes;
}

function setTime(t) {
  if (state.fleet) {
    setFleetTime(t); // fleet.js
    return;
  }
  if (!state.plan) return;
  const T = state.T;
  state.t = Math.min(Math.max(t, 0), T);
  const v = state.toScreen;
  const traj = state.plan.trajectory;
  const x = sampleAt(traj.x, T, state.t);
  const y = sampleAt(traj.y, T, state.t);
  const psi = sampleAt(traj.psi, T, state.t);
  if (state.dynamic.arrows) setCurrent(state.dynamic.arrows, state.t);
  state.dynamic.vehicle.setAttribute(
    "transform", `translate(${v.x(x).toFixed(2)},${v.y(y).toFixed(2)}) rotate(${(-psi * 180 / Math.PI).toFixed(2)})`);
  const notes = moveObstacles(state.t, (ox, oy) => Math.hypot(x - ox, y - oy));
  for (const r of state.dynamic.ruled) r.path.setAttribute("d", keepOutPath(r, state.t, T, v));
  $("slider").value = String(Math.round((state.t / T) * 1000));
  showReadout(`vehicle (${x.toFixed(2)}, ${y.toFixed(2)}) m;  distances `, notes);
}

// the clock, the readout (``prefix`` then every note, those inside a keep-out marked) and the
// inputs chart's cursor at the slider's time: a plan's and a fleet's
function showReadout(prefix, notes) {
  $("clock").textContent = `t = ${state.t.toFixed(2)} s`;
  const readout = $("readout");
  readout.replaceChildren();
  readout.appendChild(document.createTextNode(prefix));
  notes.forEach((note, i) => {
    readout.appendChild(html("span", (i ? ", " : "") + note.text + (note.inside ? " inside!" : ""), note.inside ? "bad" : ""));
  });
  const cursor = $("inputs-cursor");
  if (cursor) {
    const cxp = state.inputsX(state.t).toFixed(2);
    cursor.setAttribute("x1", cxp);
    cursor.setAttribute("x2", cxp);
  }
}

// ------------------------------------------------------------------ inputs chart

function drawInputs() {
  const svg = $("inputs");
  svg.replaceChildren();
  const c = state.plan.controls;
  const T = state.T;
  const [L, R, Tp, B] = [52, 90, 12, 24];
  const h = 190;
  const values = [...c.X, ...c.Y, ...c.Z];
  let lo = Math.min(0, ...values);
  let hi = Math.max(0, ...values);
  if (hi - lo < 1e-9) { lo -= 1; hi += 1; }
  const px = (t) => L + (t / T) * (W - L - R);
  const py = (u) => Tp + (1 - (u - lo) / (hi - lo)) * (h - Tp - B);
  state.inputsX = px;
  const g = el("g", { class: "grid" }, svg);
  const step = niceStep(hi - lo, 4);
  for (let u = Math.ceil(lo / step) * step; u <= hi; u += step) {
    el("line", { x1: L, x2: W - R, y1: py(u), y2: py(u) }, g);
    el("text", { x: 2, y: py(u) + 4 }, g).textContent = fmt(u, 3);
  }
  const tstep = niceStep(T, 8);
  for (let t = 0; t <= T + 1e-9; t += tstep) {
    el("text", { x: px(t) - 6, y: h - 6 }, g).textContent = fmt(t, 3);
  }
  el("line", { x1: L, x2: W - R, y1: py(0), y2: py(0), stroke: "#999" }, svg);
  const limits = state.request.limits || {};
  for (const key of ["X", "Y", "Z"]) {
    const pts = c.t.map((t, i) => `${px(t).toFixed(1)},${py(c[key][i]).toFixed(1)}`).join(" ");
    el("polyline", { points: pts, fill: "none", stroke: INPUT_COLORS[key], "stroke-width": 1.6 }, svg);
    const bound = limits[key];
    if (typeof bound === "number") {
      for (const b of [bound, -bound]) {
        if (b >= lo && b <= hi) {
          el("line", { x1: L, x2: W - R, y1: py(b), y2: py(b), stroke: INPUT_COLORS[key], "stroke-dasharray": "3 3" }, svg);
        }
      }
    }
  }
  const legend = el("g", { class: "legend" }, svg);
  [["X (N)", "X"], ["Y (N)", "Y"], ["Z (N m)", "Z"]].forEach(([label, key], i) => {
    el("line", { x1: W - R + 8, x2: W - R + 24, y1: 20 + i * 18, y2: 20 + i * 18, stroke: INPUT_COLORS[key], "stroke-width": 3 }, legend);
    el("text", { x: W - R + 28, y: 24 + i * 18 }, legend).textContent = label;
  });
  el("text", { x: W - R + 30, y: h - 6, "font-size": 11, fill: "#7d8793" }, svg).textContent = "t (s)";
  el("line", { id: "inputs-cursor", x1: px(0), x2: px(0), y1: Tp, y2: h - B, stroke: "#000", "stroke-width": 1 }, svg);
}

// ------------------------------------------------------------------ results panel

function table(rows, head) {
  const t = html("table");
  if (head) {
    const tr = html("tr");
    for (const hcell of head) tr.appendChild(html("th", hcell));
    t.appendChild(tr);
  }
  for (const row of rows) {
    const tr = html("tr");
    for (const cell of row) {
      const td = cell instanceof Node ? html("td") : html("td", cell, typeof cell === "string" && /^[-\d.e+]+$/.test(cell) ? "num" : "");
      if (cell instanceof Node) td.appendChild(cell);
      tr.appendChild(td);
    }
    t.appendChild(tr);
  }
  return t;
}

function showResults() {
  const p = state.plan;
  const box = $("summary");
  box.replaceChildren();
  const status = html("span", p.status, "status " + (p.status === "optimal" ? "optimal" : "other"));
  const head = html("p");
  head.appendChild(status);
  head.appendChild(document.createTextNode(`  method ${p.method}`));
  box.appendChild(head);
  box.appendChild(html("p", p.message, "message"));
  const frame = state.request && state.request.frame;
  if (frame) {  // a chart: the plane is NED at this origin (x north, y east)
    const o = frame.origin;
    box.appendChild(html("p", `chart origin ${fmt(o.lat, 8)}, ${fmt(o.lon, 8)} (WGS84); x north, y east`,
      "origin"));
  }

  box.appendChild(html("h2", "Energy"));
  const e = p.energy;
  box.appendChild(table([
    ["objective  ∫(X²+Y²+Z²)dt", fmt(e.objective, 6), "N² s"],
    ["paper_work (eq. 31)", fmt(e.paper_work, 6), "J"],
    ["mechanical_work", fmt(e.mechanical_work, 6), "J"],
    ["positive_work", fmt(e.positive_work, 6), "J"],
    ...(typeof p.horizon === "number" ? [["arrival time T", fmt(p.horizon, 6), "s"]] : []),
    ...(typeof e.total_cost === "number" ? [["total_cost  objective + time_weight T", fmt(e.total_cost, 6), "N² s"]] : []),
  ]));

  box.appendChild(html("h2", "Clearance (continuous time)"));
  if (p.clearance.length) {
    box.appendChild(table(p.clearance.map((c) => [
      c.name, fmt(c.required, 4), fmt(c.min_distance, 6), fmt(c.at_time, 4),
      html("span", c.satisfied ? "✓" : "✗", c.satisfied ? "ok" : "bad"),
    ]), ["obstacle", "required (m)", "min distance (m)", "at t (s)", ""]));
  } else {
    box.appendChild(html("p", "no obstacles", "message"));
  }

  box.appendChild(html("h2", "Cross-check"));
  const cc = p.cross_check;
  if (cc) {
    box.appendChild(table([
      ["collocation objective", fmt(cc.collocation_objective, 7)],
      ["indirect objective", fmt(cc.indirect_objective, 7)],
      ["relative gap", fmt(cc.relative_gap, 3)],
      ["max position gap (m)", fmt(cc.max_position_gap, 3)],
    ]));
  } else {
    const why = p.method === "both" ? "the indirect solve did not converge (see warnings)" : "choose method \"both\" for a cross-check";
    box.appendChild(html("p", why, "message"));
  }

  const s = p.solver || {};
  const solverRows = [];
  if (typeof s.total_time === "number") solverRows.push(["solve time (s)", fmt(s.total_time, 3)]);
  if (s.starts_tried !== undefined) solverRows.push(["starts converged / tried", `${s.starts_converged} / ${s.starts_tried}`]);
  if (s.mesh_refinements !== undefined) solverRows.push(["mesh refinements", String(s.mesh_refinements)]);
  if (typeof s.dynamics_max_position_gap === "number") solverRows.push(["re-simulation gap (m)", fmt(s.dynamics_max_position_gap, 3)]);
  if (solverRows.length) {
    box.appendChild(html("h2", "Solver"));
    box.appendChild(table(solverRows));
  }
  const current = state.request.current;
  if (current) {
    box.appendChild(html("h2", "Current"));
    const rows = [["Vx (m/s)", String(current.x ?? 0)], ["Vy (m/s)", String(current.y ?? 0)]];
    if (state.current && typeof state.current.max_speed === "number") {
      rows.push(["largest speed shown (m/s)", fmt(state.current.max_speed, 3)]);
    }
    box.appendChild(table(rows));
  }
  if (p.tracking) {
    box.appendChild(html("h2", "Tracking"));
    box.appendChild(table([
      ["rms position error (m)", fmt(p.tracking.rms_position_error, 3)],
      ["max position error (m)", fmt(p.tracking.max_position_error, 3)],
    ]));
  }
  if (p.warnings && p.warnings.length) {
    box.appendChild(html("h2", "Warnings"));
    const ul = html("ul", null, "warnings");
    for (const w of p.warnings) ul.appendChild(html("li", w));
    box.appendChild(ul);
  }
}

// ------------------------------------------------------------------ animation

function frame(now) {
  if (!state.playing) return;
  if (state.lastFrame !== null) {
    const dt = ((now - state.lastFrame) / 1000) * Number($("speed").value);
    setTime(state.t + dt);
    if (state.t >= state.T) {
      pause();
      return;
    }
  }
  state.lastFrame = now;
  requestAnimationFrame(frame);
}

function play() {
  if (!state.plan && !state.fleet) return;
  if (state.t >= state.T) setTime(0);
  state.playing = true;
  state.lastFrame = null;
  $("play").textContent = "Pause";
  requestAnimationFrame(frame);
}

function pause() {
  state.playing = false;
  $("play").textContent = "Play";
}

// ------------------------------------------------------------------ wiring

$("load").addEventListener("click", () => loadExample($("example").value));
$("plan").addEventListener("click", plan);
$("picture").addEventListener("click", picture);
$("play").addEventListener("click", () => (state.playing ? pause() : play()));
$("slider").addEventListener("input", (ev) => {
  pause();
  setTime((Number(ev.target.value) / 1000) * state.T);
});
loadExamples().catch((e) => showError({ title: "Could not load the examples", detail: String(e) }));
