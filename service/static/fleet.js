// auvplan live page: a fleet (a POST /plan body with `vehicles`) and its answer drawn, from
// what the answer holds: every vehicle's answered trajectory in its own colour (a legend of
// their names), every pair's distance over time against the separation with the closest pair
// marked, and the fleet's figures. The shared obstacles, zones and current are drawn by the
// single plan's own code (app.js, loaded before this file).
"use strict";

// the vehicles' colours (as service/outputs/fleet_plot.py draws them; none an obstacle's)
const FLEET_COLORS = ["#1f3b73", "#b5179e", "#0b7a75", "#8f5b00", "#5e3c99", "#3a86ff", "#6a994e", "#000000"];
const PAIR_COLORS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf"];
const PAIR_LEGEND_ROWS = 8; // pairs named beside the chart (the others are summed up)

function fleetColor(k, n) {
  if (n <= FLEET_COLORS.length) return FLEET_COLORS[k];
  return `hsl(${Math.round((300 * k) / n)}, 70%, 38%)`;
}

// a series sampled at increasing times `ts`, at time t: linear between samples, held at the
// ends (a vehicle stays at its goal after its arrival)
function interpAt(ts, vs, t) {
  const n = ts.length;
  if (t <= ts[0]) return vs[0];
  if (t >= ts[n - 1]) return vs[n - 1];
  let lo = 0;
  let hi = n - 1;
  while (hi - lo > 1) {
    const mid = (lo + hi) >> 1;
    if (ts[mid] <= t) lo = mid;
    else hi = mid;
  }
  const f = (t - ts[lo]) / (ts[hi] - ts[lo]);
  return vs[lo] * (1 - f) + vs[hi] * f;
}

function extent(values) {
  let lo = Infinity;
  let hi = -Infinity;
  for (const v of values) {
    if (v < lo) lo = v;
    if (v > hi) hi = v;
  }
  return [lo, hi];
}

// the fields the vehicles share as a single plan's body (the first vehicle's), for the
// endpoints that take a plan request (a forecast's current is cut to it)
function planShaped(body) {
  if (!body || !Array.isArray(body.vehicles)) return body;
  const { vehicles, separation, pairs, scheme, sweeps, ...shared } = body;
  const first = vehicles[0];
  return { ...shared, start: first.start, goal: first.goal, horizon: first.horizon ?? body.horizon };
}

// the vehicles answered with a trajectory (one without, as when the fleet's time ran out, is
// not drawn), each in the colour of its place in the answer
function fleetPaths(answer) {
  const n = answer.vehicles.length;
  return answer.vehicles.map((v, k) => {
    const tr = v.plan.trajectory;
    return { name: v.name, plan: v.plan, t: tr.t, x: tr.x, y: tr.y, color: fleetColor(k, n) };
  }).filter((p) => p.t.length);
}

// every pair's distance at the union of their sample times (i before j, as the answer's pairs)
function pairSeries(paths, answer) {
  const required = new Map(answer.pairs.map((p) => [p.vehicles.join("\u0000"), p.required]));
  const out = [];
  paths.forEach((a, i) => {
    paths.slice(i + 1).forEach((b) => {
      const t = a.t === b.t || a.t.join() === b.t.join()
        ? a.t
        : [...new Set([...a.t, ...b.t])].sort((p, q) => p - q);
      const d = t.map((s) => Math.hypot(interpAt(a.t, a.x, s) - interpAt(b.t, b.x, s),
        interpAt(a.t, a.y, s) - interpAt(b.t, b.y, s)));
      const req = required.get(`${a.name}\u0000${b.name}`) ?? required.get(`${b.name}\u0000${a.name}`);
      out.push({ a, b, name: `${a.name}-${b.name}`, t, d, required: req ?? state.fleet.separation });
    });
  });
  return out;
}

// Draw a fleet's answer; false (and the error shown) when it cannot be
async function showFleet(body, result) {
  const paths = fleetPaths(result);
  if (!paths.length) { // no vehicle has a plan: nothing to draw
    forgetPlan();
    showError({ title: `No plan (${result.status})`, detail: result.message });
    return false;
  }
  const T = Math.max(...paths.map((p) => p.t[p.t.length - 1]));
  const obstacles = await obstaclePaths(body.obstacles || [], T, (body.options || {}).uncertainty_factor);
  if (!obstacles) return false;
  const zones = await zoneRings(body);
  if (!zones) return false;
  pause();
  state.zones = zones;
  state.request = body;
  state.plan = null;
  state.obstacles = obstacles;
  state.T = T;
  state.t = 0;
  state.fleet = { answer: result, paths, separation: Number(body.separation), pairs: [] };
  state.fleet.pairs = pairSeries(paths, result);
  state.current = body.current ? await currentField(body.current, fleetView(), T) : null;
  drawFleetScene();
  drawPairChart();
  showFleetResults();
  for (const id of ["play", "slider", "picture"]) $(id).disabled = false;
  setTime(0);
  return true;
}

// the view of a box about every vehicle's path (padded by half the separation at least)
function fleetView() {
  const [x0, x1] = extent(state.fleet.paths.flatMap((p) => [...extent(p.x)]));
  const [y0, y1] = extent(state.fleet.paths.flatMap((p) => [...extent(p.y)]));
  return computeView({ x: [x0, x1], y: [y0, y1] }, state.fleet.separation / 2);
}

function drawFleetScene() {
  const svg = $("scene");
  svg.replaceChildren();
  const f = state.fleet;
  const v = fleetView();
  state.toScreen = v;
  const obs = state.obstacles.obstacles;
  const T = state.T;
  drawGrid(svg, v);
  drawZones(svg, v);
  const arrows = drawCurrent(svg, v);
  drawObstacles(svg, v, obs, T, []);
  for (const p of f.paths) {
    el("path", { d: pathData(p.x, p.y, v), class: "fleet-path", "data-vehicle": p.name, fill: "none",
      stroke: p.color, "stroke-width": 2.5, "stroke-linejoin": "round" }, svg);
    MARK_FRACTIONS.forEach((fr, j) => {
      const cx = v.x(interpAt(p.t, p.x, fr * T));
      const cy = v.y(interpAt(p.t, p.y, fr * T));
      marker(MARK_SHAPES[j], cx, cy, 4.5, { fill: p.color }, svg);
    });
    const last = p.x.length - 1;
    marker("square", v.x(p.x[0]), v.y(p.y[0]), 6, { fill: p.color, stroke: "#000", class: "fleet-start" }, svg);
    marker("diamond", v.x(p.x[last]), v.y(p.y[last]), 7, { fill: p.color, stroke: "#000", class: "fleet-goal" }, svg);
    el("text", { x: v.x(p.x[0]) + 9, y: v.y(p.y[0]) + 17, fill: p.color, "font-size": 12,
      "font-weight": 600 }, svg).textContent = p.name;
  }
  // the moving parts: the obstacles, and each vehicle with a disk of half the separation
  const dynamic = { obstacles: drawObstaclesNow(svg, v, obs), vehicles: [], arrows, ruled: [] };
  for (const p of f.paths) {
    const g = el("g", { class: "fleet-now", "data-vehicle": p.name }, svg);
    el("circle", { r: (f.separation / 2) * v.s, fill: p.color, "fill-opacity": 0.15, stroke: p.color }, g);
    el("circle", { r: 5, fill: p.color, stroke: "#fff", "stroke-width": 1.5 }, g);
    dynamic.vehicles.push(g);
  }
  state.dynamic = dynamic;
  drawLegend(svg, obs, f.paths.map((p) => [p.name, p.color]));
}

// every pair's distance over [0, T] in the inputs' place, the separation a dashed line, the
// closest pair's least distance (the answer's) circled
function drawPairChart() {
  const svg = $("inputs");
  svg.replaceChildren();
  const f = state.fleet;
  const T = state.T;
  const [L, R, Tp, B] = [52, 150, 12, 24];
  const h = 190;
  const required = [...new Set(f.pairs.map((p) => p.required))];
  const hi = 1.05 * Math.max(...f.pairs.map((p) => extent(p.d)[1]), ...required);
  const px = (t) => L + (t / T) * (W - L - R);
  const py = (d) => Tp + (1 - d / hi) * (h - Tp - B);
  state.inputsX = px;
  const g = el("g", { class: "grid" }, svg);
  const step = niceStep(hi, 4);
  for (let d = 0; d <= hi; d += step) {
    el("line", { x1: L, x2: W - R, y1: py(d), y2: py(d) }, g);
    el("text", { x: 2, y: py(d) + 4 }, g).textContent = fmt(d, 3);
  }
  const tstep = niceStep(T, 8);
  for (let t = 0; t <= T + 1e-9; t += tstep) {
    el("text", { x: px(t) - 6, y: h - 6 }, g).textContent = fmt(t, 3);
  }
  f.pairs.forEach((p, k) => {
    const pts = p.t.map((t, i) => `${px(t).toFixed(1)},${py(p.d[i]).toFixed(1)}`).join(" ");
    el("polyline", { points: pts, class: "pair-distance", "data-pair": p.name, fill: "none",
      stroke: PAIR_COLORS[k % PAIR_COLORS.length], "stroke-width": 1.4 }, svg);
  });
  required.forEach((s, k) => {
    el("line", { id: k ? `separation-line-${k}` : "separation-line", class: "separation", x1: L,
      x2: W - R, y1: py(s), y2: py(s), stroke: "#000", "stroke-dasharray": "6 4" }, svg);
  });
  const c = f.answer.closest;
  if (c) {
    el("circle", { id: "closest-mark", cx: px(c.at_time), cy: py(c.min_distance), r: 6, fill: "none",
      stroke: "#d62728", "stroke-width": 2 }, svg);
  }
  const legend = el("g", { class: "legend" }, svg);
  const rows = f.pairs.slice(0, PAIR_LEGEND_ROWS).map((p, k) => [p.name, PAIR_COLORS[k % PAIR_COLORS.length]]);
  rows.forEach(([label, color], i) => {
    el("line", { x1: W - R + 8, x2: W - R + 24, y1: 16 + i * 16, y2: 16 + i * 16, stroke: color, "stroke-width": 3 }, legend);
    el("text", { x: W - R + 28, y: 20 + i * 16 }, legend).textContent = label;
  });
  const more = f.pairs.length - rows.length;
  const y = 20 + rows.length * 16;
  el("text", { x: W - R + 8, y }, legend).textContent = more > 0 ? `+${more} more pairs` : "";
  el("line", { x1: W - R + 8, x2: W - R + 24, y1: y + 12, y2: y + 12, stroke: "#000", "stroke-dasharray": "4 3" }, legend);
  el("text", { x: W - R + 28, y: y + 16 }, legend).textContent = "separation";
  el("text", { x: W - R + 30, y: h - 6, "font-size": 11, fill: "#7d8793" }, svg).textContent = "t (s)";
  el("text", { x: L + 4, y: Tp + 10, "font-size": 11, fill: "#7d8793" }, svg).textContent = "distance (m)";
  el("line", { id: "inputs-cursor", x1: px(0), x2: px(0), y1: Tp, y2: h - B, stroke: "#000", "stroke-width": 1 }, svg);
}

function setFleetTime(t) {
  const f = state.fleet;
  const T = state.T;
  state.t = Math.min(Math.max(t, 0), T);
  const v = state.toScreen;
  const at = new Map(f.paths.map((p) => [p.name, [interpAt(p.t, p.x, state.t), interpAt(p.t, p.y, state.t)]]));
  f.paths.forEach((p, k) => {
    const [x, y] = at.get(p.name);
    state.dynamic.vehicles[k].setAttribute("transform", `translate(${v.x(x).toFixed(2)},${v.y(y).toFixed(2)})`);
  });
  if (state.dynamic.arrows) setCurrent(state.dynamic.arrows, state.t);
  const nearest = (ox, oy) => Math.min(...[...at.values()].map(([x, y]) => Math.hypot(x - ox, y - oy)));
  const notes = f.pairs.map((p) => {
    const [xa, ya] = at.get(p.a.name);
    const [xb, yb] = at.get(p.b.name);
    const d = Math.hypot(xa - xb, ya - yb);
    return { text: `${p.name}: ${d.toFixed(2)} m`, inside: d < p.required * (1 - 1e-6) };
  });
  notes.push(...moveObstacles(state.t, nearest));
  $("slider").value = String(Math.round((state.t / T) * 1000));
  showReadout("distances ", notes);
}

function showFleetResults() {
  const a = state.fleet.answer;
  const box = $("summary");
  box.replaceChildren();
  const head = html("p");
  head.appendChild(html("span", a.status, "status " + (a.status === "optimal" ? "optimal" : "other")));
  head.appendChild(document.createTextNode(`  scheme ${a.scheme}`));
  box.appendChild(head);
  box.appendChild(html("p", a.message, "message"));
  const frame = state.request.frame;
  if (frame) {
    const o = frame.origin;
    box.appendChild(html("p", `chart origin ${fmt(o.lat, 8)}, ${fmt(o.lon, 8)} (WGS84); x north, y east`,
      "origin"));
  }
  const c = a.closest;
  box.appendChild(html("h2", "Fleet"));
  box.appendChild(table([
    ["total energy  Σ∫(X²+Y²+Z²)dt", fmt(a.total_energy, 6), "N² s"],
    ["closest pair", c.vehicles.join("-"), ""],
    ["closest distance", fmt(c.min_distance, 6), "m"],
    ["at t", fmt(c.at_time, 4), "s"],
    ["separation", fmt(c.required, 4), "m"],
    ["proven apart", html("span", c.satisfied ? "✓" : "✗", c.satisfied ? "ok" : "bad"), ""],
    ["order", a.order.join(", "), ""],
    ["swaps", String(a.swaps), ""],
    ["planning time", fmt(a.planning_seconds, 3), "s"],
  ]));
  box.appendChild(html("h2", "Vehicles"));
  const swatch = (p) => {
    const s = html("span", `■ ${p.name}`);
    s.style.color = p.color;
    return s;
  };
  box.appendChild(table(state.fleet.paths.map((p) => [
    swatch(p), p.plan.status, fmt(p.plan.energy.objective, 6), fmt(p.t[p.t.length - 1], 4),
  ]), ["vehicle", "status", "objective (N² s)", "arrival (s)"]));
  box.appendChild(html("h2", "Pairs (continuous time)"));
  box.appendChild(table(a.pairs.map((p) => [
    p.vehicles.join("-"), fmt(p.required, 4), fmt(p.min_distance, 6), fmt(p.at_time, 4),
    html("span", p.satisfied ? "✓" : "✗", p.satisfied ? "ok" : "bad"),
  ]), ["pair", "required (m)", "min distance (m)", "at t (s)", ""]));
  const warnings = [...(a.warnings || []), ...state.fleet.paths.flatMap((p) => (p.plan.warnings || []).map((w) => `${p.name}: ${w}`))];
  if (warnings.length) {
    box.appendChild(html("h2", "Warnings"));
    const ul = html("ul", null, "warnings");
    for (const w of warnings) ul.appendChild(html("li", w));
    box.appendChild(ul);
  }
}
