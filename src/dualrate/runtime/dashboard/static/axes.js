// The dualrate dashboard of two axes (Figure 12 live): long-polls the /api/state of this
// page's server and of its peer (?peer=URL: the other axis's dashboard), tells the axes apart
// by their plant id (1: X, 2: Y), and draws each axis's r and y against t, the path (x, y)
// of the periods both have closed against the reference's, and the two axes' counters.
"use strict";

const WINDOW = 3000; // periods kept per axis
const LIMIT = 500; // periods asked for per request
const PLANT_Y = 2; // the Y axis's plant id (scenarios.axes.AXIS_PLANT_IDS); any other is X

const AXES = { x: null, y: null }; // axis -> { k, t, r, y, state }
const S = { drawn: true, rev: 0 };

function sleep(ms) {
  return new Promise((resolve) => setTimeout(resolve, ms));
}

function text(id, value) {
  const el = document.getElementById(id);
  if (el && el.textContent !== String(value)) el.textContent = String(value);
}

function sources() {
  const own = new URL(".", window.location.href).href;
  const peer = new URLSearchParams(window.location.search).get("peer");
  return peer ? [own, new URL(peer, own).href] : [own];
}

function emptyAxis() {
  return { k: [], t: [], r: [], y: [], state: null };
}

function append(ax, state) {
  const rec = state.records;
  for (const f of ["k", "t", "r", "y"]) ax[f].push(...rec[f]);
  const extra = ax.k.length - WINDOW;
  if (extra > 0) for (const f of ["k", "t", "r", "y"]) ax[f].splice(0, extra);
  ax.state = state;
}

function paired() {
  // the periods both axes have closed, by k: (x, y) measured and (r_x, r_y)
  const X = AXES.x, Y = AXES.y;
  const out = { x: [], y: [], rx: [], ry: [] };
  if (!X || !Y) return out;
  const at = new Map(Y.k.map((k, i) => [k, i]));
  for (let i = 0; i < X.k.length; i++) {
    const j = at.get(X.k[i]);
    if (j === undefined) continue;
    out.x.push(X.y[i]); out.y.push(Y.y[j]); out.rx.push(X.r[i]); out.ry.push(Y.r[j]);
  }
  return out;
}

const CONFIG = { displayModeBar: false, responsive: true };

function layout(extra) {
  return { margin: { l: 55, r: 15, t: 30, b: 40 }, legend: { orientation: "h", y: 1.1 },
           datarevision: S.rev, ...extra };
}

function drawAxis(name) {
  const ax = AXES[name];
  if (!ax) return;
  const run = ax.state.run;
  Plotly.react(`plot-${name}`, [
    { x: ax.t, y: ax.r, name: `r_${name}`, mode: "lines", line: { color: "#555" } },
    { x: ax.t, y: ax.y, name: `${name} (sampled at kNT)`, mode: "lines+markers",
      marker: { size: 3 }, line: { color: name === "x" ? "#1f77b4" : "#d62728" } },
  ], layout({ title: { text: `${name.toUpperCase()} axis, ${run.strategy}`, font: { size: 13 } },
       xaxis: { title: { text: "t (s)" } }, yaxis: { title: { text: "m" } } }), CONFIG);
}

function drawPath(p) {
  Plotly.react("plot-xy", [
    { x: p.rx, y: p.ry, name: "reference (r_x, r_y)", mode: "lines",
      line: { color: "#999", dash: "dot" } },
    { x: p.x, y: p.y, name: "measured (x, y) at kNT", mode: "lines+markers",
      marker: { size: 3 }, line: { color: "#2ca02c" } },
  ], layout({ title: { text: "the path in the plane (Figure 12)", font: { size: 13 } },
       margin: { l: 55, r: 15, t: 30, b: 80 }, legend: { orientation: "h", y: -0.12 },
       xaxis: { title: { text: "x (m)" } }, yaxis: { title: { text: "y (m)" }, scaleanchor: "x" } }),
  CONFIG);
}

function counterRows() {
  const get = (ax, path) => {
    let v = ax && ax.state;
    for (const p of path) v = v == null ? undefined : v[p];
    return v === undefined || v === null ? "-" :
      typeof v === "number" && !Number.isInteger(v) ? v.toFixed(3) : String(v);
  };
  const names = new Set();
  for (const ax of [AXES.x, AXES.y]) {
    if (!ax) continue;
    for (const s of Object.keys(ax.state.counters.applied || {})) names.add(`applied.${s}`);
    for (const s of Object.keys(ax.state.counters.packets || {})) names.add(`packets.${s}`);
  }
  const rows = [["strategy", ["run", "strategy"]], ["received (datagrams)", ["counters", "received"]],
    ["accepted", ["counters", "accepted"]]];
  for (const n of [...names].sort()) rows.push([n.replace(".", ": "), ["counters", ...n.split(".")]]);
  rows.push(["lateness p99 (ms)", ["lateness", "p99_ms"]]);
  return rows.map(([label, path]) => [label, path.join("."), get(AXES.x, path), get(AXES.y, path)]);
}

function drawCounters() {
  const html = counterRows().map(([label, key, x, y]) =>
    `<tr><td>${label}</td><td class="n" data-axis="x" data-key="${key}">${x}</td>` +
    `<td class="n" data-axis="y" data-key="${key}">${y}</td></tr>`).join("");
  const body = document.getElementById("counters-body");
  if (body.innerHTML !== html) body.innerHTML = html;
}

function draw() {
  S.drawn = true;
  for (const name of ["x", "y"]) {
    const ax = AXES[name];
    if (!ax) continue;
    text(`periods-${name}`, ax.state.periods);
    const el = document.getElementById(`status-${name}`);
    el.className = `status ${ax.state.status}`;
    text(`status-${name}`, ax.state.status);
    drawAxis(name);
  }
  const p = paired();
  text("paired", p.x.length);
  drawPath(p);
  drawCounters();
}

async function follow(base) {
  let since = 0, session = null;
  for (;;) {
    let state;
    try {
      const wait = session === null ? 0 : 5;
      const resp = await fetch(`${base}api/state?since=${since}&limit=${LIMIT}&wait=${wait}`,
                               { cache: "no-store" });
      if (!resp.ok) throw new Error(`HTTP ${resp.status}`);
      state = await resp.json();
    } catch (err) {
      await sleep(500);
      continue;
    }
    const name = state.run.plant_id === PLANT_Y ? "y" : "x";
    if (state.run.session !== session) { // a new run (experiment: the next strategy)
      session = state.run.session;
      since = 0;
      AXES[name] = emptyAxis();
      if (state.since !== 0) continue;
    }
    append(AXES[name], state);
    since = state.next;
    S.rev += 1;
    if (S.drawn) {
      S.drawn = false;
      requestAnimationFrame(draw);
    }
    if (state.status === "finished" && state.next >= state.periods) await sleep(1000);
  }
}

for (const base of sources()) follow(base);
