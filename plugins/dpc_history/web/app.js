// dpc live view and history page. No third-party code: the page draws its plots on
// canvas itself. Every value from the server is written with textContent (hole ids and
// reasons come from files), never as HTML. The page only reads: GET and EventSource.
"use strict";

const AXES = ["x", "y", "z", "w", "p", "r"];
const COLORS = { x: "#d62728", y: "#2ca02c", z: "#1f77b4", w: "#9467bd", p: "#ff7f0e", r: "#17becf" };
const STATUS = new Set(["pending", "correcting", "inserted", "failed", "aborted", "running",
  "completed", "completed_with_failures", "interrupted", "waiting"]);
const $ = (id) => document.getElementById(id);

function el(tag, text, cls) {
  const e = document.createElement(tag);
  if (text !== undefined && text !== null) e.textContent = String(text);
  if (cls) e.className = cls;
  return e;
}
function num(v, d = 4) { return (v === null || v === undefined || !isFinite(v)) ? "—" : Number(v).toFixed(d); }
function statusSpan(s) { return el("span", s, "st " + (STATUS.has(s) ? "st-" + s : "")); }

// ---- plotting ------------------------------------------------------------------------------
function plot(canvas, series, tol, unit, xlabel) {
  // series: [{name, color, xs, ys, marks?}], band ±tol
  const dpr = window.devicePixelRatio || 1;
  const w = canvas.clientWidth || 900, h = canvas.clientHeight || 220;
  if (canvas.width !== Math.round(w * dpr)) { canvas.width = Math.round(w * dpr); canvas.height = Math.round(h * dpr); }
  const g = canvas.getContext("2d");
  g.setTransform(dpr, 0, 0, dpr, 0, 0);
  g.clearRect(0, 0, w, h);
  const L = 56, R = 70, T = 8, B = 24;
  let x0 = Infinity, x1 = -Infinity, y0 = -(tol || 0) * 2, y1 = (tol || 0) * 2;
  for (const s of series) for (let i = 0; i < s.xs.length; i++) {
    const x = s.xs[i], y = s.ys[i];
    if (x < x0) x0 = x; if (x > x1) x1 = x;
    if (y !== null && isFinite(y)) { if (y < y0) y0 = y; if (y > y1) y1 = y; }
  }
  if (!isFinite(x0)) { x0 = 0; x1 = 1; }
  if (x1 - x0 < 1e-9) x1 = x0 + 1;
  if (y1 - y0 < 1e-9) { y0 -= 1; y1 += 1; }
  const pad = (y1 - y0) * 0.05; y0 -= pad; y1 += pad;
  const X = (x) => L + (x - x0) / (x1 - x0) * (w - L - R);
  const Y = (y) => T + (y1 - y) / (y1 - y0) * (h - T - B);
  if (tol) { g.fillStyle = "rgba(44,160,44,0.13)"; g.fillRect(L, Y(tol), w - L - R, Y(-tol) - Y(tol)); }
  g.strokeStyle = "#c9ced8"; g.lineWidth = 1; g.strokeRect(L, T, w - L - R, h - T - B);
  g.fillStyle = "#6b7385"; g.font = "11px system-ui, sans-serif";
  for (const v of [y0 + pad, 0, y1 - pad]) { g.fillText(v.toFixed(3), 4, Y(v) + 4); }
  g.fillText(x0.toFixed(1), L, h - 8); g.fillText(x1.toFixed(1) + " " + xlabel, w - R - 60, h - 8);
  g.fillText(unit, w - R + 8, h - B);
  series.forEach((s, k) => {
    g.strokeStyle = s.color; g.fillStyle = s.color; g.lineWidth = 1.5; g.beginPath();
    let on = false;
    for (let i = 0; i < s.xs.length; i++) {
      const y = s.ys[i];
      if (y === null || !isFinite(y)) { on = false; continue; }
      if (on) g.lineTo(X(s.xs[i]), Y(y)); else g.moveTo(X(s.xs[i]), Y(y));
      on = true;
      g.fillRect(X(s.xs[i]) - 2, Y(y) - 2, 4, 4);
    }
    g.stroke();
    g.fillText(s.name, w - R + 8, T + 14 + 14 * k);
  });
}

// ---- live ------------------------------------------------------------------------------------
const live = { job: {}, holes: new Map(), cycles: [], tracker: {}, dirty: false, drawnWall: null,
  lags: [], lastEvent: null, newest: null };
window.dpcLive = live;

function lagStats() {
  const a = live.lags.slice().sort((p, q) => p - q);
  if (!a.length) return null;
  const q = (f) => a[Math.min(a.length - 1, Math.floor(f * a.length))];
  return { n: a.length, p50: q(0.5), p95: q(0.95), max: a[a.length - 1] };
}
window.dpcLag = lagStats;

function renderJob() {
  const j = live.job;
  $("job-recipe").textContent = j.recipe || "";
  const st = $("job-status"); st.textContent = j.status || ""; st.className = "badge st st-" + (STATUS.has(j.status) ? j.status : "");
  const done = j.done || 0, total = j.total || 0;
  $("job-bar").style.width = total ? (100 * done / total).toFixed(1) + "%" : "0";
  $("job-progress").textContent = `${done} of ${total} holes done` + (j.seed !== undefined ? ` · seed ${j.seed}` : "") + (j.clock ? ` · clock ${j.clock}` : "");
  $("job-error").textContent = j.error || "";
}
function renderHoles() {
  const body = $("holes"); body.replaceChildren();
  for (const h of live.holes.values()) {
    const tr = el("tr"); tr.dataset.key = h.key; tr.dataset.status = h.status;
    tr.append(el("td", h.round), el("td", h.id));
    const td = el("td"); td.append(statusSpan(h.status)); tr.append(td);
    tr.append(el("td", num(h.time_to_tolerance_s, 2)), el("td", h.cycles ?? "—"), el("td", h.reason || ""));
    body.append(tr);
  }
}
function renderTracker(t, corrections) {
  if (!t) return;
  $("trk-rate").textContent = t.rate_hz ? `${num(t.rate_hz, 1)} Hz` : "—";
  $("trk-cycle").textContent = (t.frame_hz ? `frames ${num(t.frame_hz, 1)} Hz` : "") + (t.cycle_hz ? ` · corrections ${num(t.cycle_hz, 1)} Hz` : "") || "—";
  $("trk-samples").textContent = t.samples ?? "—";
  if (corrections !== undefined) $("corr-count").textContent = corrections;
}
function renderVisibility() {
  const t = live.tracker;
  const age = t.last_wall ? Date.now() / 1000 - t.last_wall : null;
  const running = live.job.status === "running";
  const seen = (t.visible || []).join(", ");
  $("trk-visible").textContent = age === null ? "—" : (running && age > 1.0 ? `no frame for ${age.toFixed(1)} s` : (t.stale ? "stale frame; " : "") + (seen ? "sees " + seen : "nothing visible"));
}
function renderCorrection(c) {
  const body = $("corr-last"); body.replaceChildren();
  if (!c) return;
  AXES.forEach((a, i) => { const tr = el("tr"); tr.append(el("th", a), el("td", num(c[i], 4) + (i < 3 ? " mm" : " °"))); body.append(tr); });
}
function draw() {
  live.dirty = false;
  const cs = live.cycles;
  const tol = [live.job.tol_mm, live.job.tol_deg];
  const xs = cs.map((c) => c.t);
  const ser = (names) => names.map((a) => ({ name: a, color: COLORS[a], xs, ys: cs.map((c) => c.err ? c.err[AXES.indexOf(a)] : null) }));
  plot($("plot-pos"), ser(["x", "y", "z"]), tol[0], "mm", "s");
  plot($("plot-rot"), ser(["w", "p", "r"]), tol[1], "deg", "s");
  const last = cs[cs.length - 1];
  $("plot-hole").textContent = last ? `${last.hole} (round ${last.round})` : "—";
  $("plot-state").textContent = last ? `${last.state}, cycle ${last.cycle}, t ${num(last.t, 2)} s` : "";
  document.body.dataset.cycles = String(cs.length);
  renderVisibility();
  stampLag();
}
function stampLag() {
  const ev = live.newest;  // display lag: from the server's publishing to the frame drawn
  if (ev && live.lastEvent !== ev) {
    live.lags.push(Date.now() - ev.wall * 1000); if (live.lags.length > 5000) live.lags.shift();
    live.lastEvent = ev;
    const s = lagStats();
    if (s) $("lag").textContent = `${s.p50.toFixed(0)} ms median, ${s.p95.toFixed(0)} ms p95, ${s.max.toFixed(0)} ms max over ${s.n} updates`;
  }
}
// the plots are redrawn when a cycle arrives; a tracker frame only changes text
function schedule() { if (!live.dirty) { live.dirty = true; requestAnimationFrame(draw); } }
let lagPending = false;
function scheduleLag() { if (!lagPending) { lagPending = true; requestAnimationFrame(() => { lagPending = false; stampLag(); }); } }

function onSnapshot(d) {
  live.job = d.job || {};
  live.holes = new Map((d.holes || []).map((h) => [h.key, h]));
  live.cycles = d.cycles || [];
  live.tracker = d.tracker || {};
  renderJob(); renderHoles(); renderTracker(d.tracker, d.corrections && d.corrections.count);
  renderCorrection(d.corrections && d.corrections.last);
  schedule();
}
function startLive() {
  const es = new EventSource("/events");
  es.addEventListener("open", () => { $("conn").textContent = "live"; });
  es.addEventListener("error", () => { $("conn").textContent = live.job.status === "running" || !live.job.status ? "reconnecting…" : "job ended: live view closed"; });
  es.addEventListener("snapshot", (e) => onSnapshot(JSON.parse(e.data)));
  es.addEventListener("job", (e) => { const d = JSON.parse(e.data); live.job = d.job; live.holes = new Map(d.holes.map((h) => [h.key, h])); renderJob(); renderHoles(); });
  es.addEventListener("cycle", (e) => {
    const c = JSON.parse(e.data);
    if (c.new_hole) live.cycles = [];
    live.cycles.push(c);
    if (live.cycles.length > 1200) live.cycles.shift();
    live.tracker = c.tracker || live.tracker;
    const h = live.holes.get(c.key);
    if (h && h.status === "pending") { h.status = "correcting"; renderHoles(); }
    else if (!h) { live.holes.set(c.key, { key: c.key, round: c.round, id: c.hole, status: "correcting" }); renderHoles(); }
    renderTracker(c.tracker, c.corrections);
    if (c.corr) renderCorrection(c.corr);
    live.newest = c;
    schedule();
  });
  es.addEventListener("frame", (e) => { const f = JSON.parse(e.data); live.tracker = f.tracker; renderTracker(f.tracker); live.newest = f; scheduleLag(); });
  es.addEventListener("hole", (e) => { const d = JSON.parse(e.data); live.holes.set(d.hole.key, d.hole); live.job.done = d.done; renderHoles(); renderJob(); });
  es.addEventListener("end", (e) => { const d = JSON.parse(e.data); live.job = d.job; renderJob(); es.close(); $("conn").textContent = "job ended: live view closed"; });
}

// ---- history -----------------------------------------------------------------------------------
async function getJSON(url) {
  const r = await fetch(url, { headers: { Accept: "application/json" } });
  const d = await r.json();
  if (!r.ok) throw new Error(d.error || r.statusText);
  return d;
}
function cell(c) { return c ? `${num(c.mean)} / ${num(c.sigma)} / ${num(c.cpk, 2)}` : "—"; }
async function loadHistory() {
  const recipe = $("recipe-filter").value;
  const q = recipe ? "?recipe=" + encodeURIComponent(recipe) : "";
  try {
    const [runs, holes] = await Promise.all([getJSON("/api/runs" + q), getJSON("/api/holes" + q)]);
    const rb = $("runs"); rb.replaceChildren();
    const recipes = new Set();
    for (const r of runs) {
      recipes.add(r.recipe);
      const tr = el("tr"); const td = el("td"); td.append(statusSpan(r.status));
      tr.append(el("td", r.id), el("td", (r.started_at || "").slice(0, 19)), el("td", r.recipe), td, el("td", `${r.inserted}/${r.holes}`), el("td", r.error || ""));
      rb.append(tr);
    }
    const sel = $("recipe-filter");
    if (!recipe) for (const name of recipes) if (![...sel.options].some((o) => o.value === name)) sel.append(new Option(name, name));
    const sb = $("spc"); sb.replaceChildren();
    for (const s of holes) {
      const tr = el("tr", undefined, "pick");
      tr.append(el("td", s.recipe), el("td", s.hole), el("td", s.count), el("td", s.failure_rate === null ? "—" : (100 * s.failure_rate).toFixed(1) + " %"));
      for (const a of AXES) tr.append(el("td", cell(s.axes[a])));
      tr.addEventListener("click", () => loadSeries(s.recipe, s.hole));
      sb.append(tr);
    }
    $("history-error").textContent = "";
  } catch (err) { $("history-error").textContent = "history: " + err.message; }
}
async function loadSeries(recipe, hole) {
  try {
    const d = await getJSON(`/api/series?recipe=${encodeURIComponent(recipe)}&hole=${encodeURIComponent(hole)}`);
    $("spc-title").textContent = `${recipe} ${hole} (${d.points.length} runs, ${d.error} final error)`;
    const xs = d.points.map((_, i) => i + 1);
    const ser = (names) => names.map((a) => ({ name: a, color: COLORS[a], xs, ys: d.points.map((p) => p.error[a]), dots: true }));
    plot($("spc-pos"), ser(["x", "y", "z"]), d.tol_mm, "mm", "run");
    plot($("spc-rot"), ser(["w", "p", "r"]), d.tol_deg, "deg", "run");
  } catch (err) { $("history-error").textContent = "history: " + err.message; }
}

// ---- tabs --------------------------------------------------------------------------------------
function show(which) {
  for (const t of ["live", "history"]) { $(t).hidden = t !== which; $("tab-" + t).classList.toggle("on", t === which); }
  if (which === "history") loadHistory();
}
document.addEventListener("DOMContentLoaded", async () => {
  $("tab-live").addEventListener("click", () => show("live"));
  $("tab-history").addEventListener("click", () => show("history"));
  $("recipe-filter").addEventListener("change", loadHistory);
  let info = { live: false, history: true };
  try { info = await getJSON("/api/info"); } catch (err) { $("conn").textContent = "server unreachable"; }
  $("tab-live").hidden = !info.live; $("tab-history").hidden = !info.history;
  if (info.live) { startLive(); show("live"); } else { $("conn").textContent = "history"; show("history"); }
  setInterval(renderVisibility, 1000);
});
