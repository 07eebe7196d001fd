// swarm watch: draws the JSON of /api/robots (pushed on /ws) and sends e-stops to /api/estop.
"use strict";

const state = {
  doc: null,            // the last /api/robots document
  arena: null,          // /api/arena: {width, height, segments, source} or null
  frames: 0,            // documents drawn (the browser test reads this)
  detections: [],       // [x, y] where robots were detecting, kept on the page (newest last)
  view: null,           // world bounds drawn: {x0, x1, y0, y1}
  socket: null,
  polling: null,
};
window.swarmWatch = state;

const $ = (id) => document.getElementById(id);
const fmt = (v, d = 2) => (v === null || v === undefined || !isFinite(v)) ? "-" : Number(v).toFixed(d);

// ------------------------------------------------------------------ data in
function connect() {
  const proto = location.protocol === "https:" ? "wss:" : "ws:";
  let ws;
  try { ws = new WebSocket(`${proto}//${location.host}/ws`); } catch (e) { startPolling(); return; }
  state.socket = ws;
  ws.onopen = () => { setConn(true, "live"); stopPolling(); };
  ws.onmessage = (ev) => { try { show(JSON.parse(ev.data)); } catch (e) { console.error(e); } };
  ws.onclose = () => { setConn(false, "reconnecting"); startPolling(); setTimeout(connect, 1000); };
}

function startPolling() {
  if (state.polling) return;
  state.polling = setInterval(async () => {
    try {
      const r = await fetch("/api/robots", { credentials: "same-origin", cache: "no-store" });
      if (r.ok) show(await r.json());
    } catch (e) { setConn(false, "no server"); }
  }, 500);
}
function stopPolling() { if (state.polling) { clearInterval(state.polling); state.polling = null; } }

function setConn(ok, text) {
  const el = $("conn");
  el.textContent = text;
  el.className = ok ? "pill" : "pill off";
}

async function loadArena() {
  try {
    const r = await fetch("/api/arena", { credentials: "same-origin" });
    if (r.ok) state.arena = (await r.json()).arena;
  } catch (e) { /* drawn without an arena */ }
}

// ------------------------------------------------------------------ e-stop
async function estop(robot) {
  const status = $("estop-status");
  status.textContent = robot ? `sending e-stop to ${robot}…` : "sending e-stop to every robot…";
  try {
    const r = await fetch("/api/estop", {
      method: "POST", credentials: "same-origin", headers: { "Content-Type": "application/json" },
      body: JSON.stringify({ robot: robot || null }),
    });
    const body = await r.json();
    if (!r.ok) { status.textContent = `E-STOP NOT SENT: ${body.error}`; return; }
    state.lastEstop = { ...body.sent, robot: robot || null };
    updateEstopStatus();
  } catch (e) {
    status.textContent = `E-STOP NOT SENT: ${e}`;
  }
}

function updateEstopStatus() {
  const sent = state.lastEstop;
  if (!sent || !state.doc) return;
  const robots = state.doc.robots.filter((r) => r.alive && (!sent.robot || r.robot === sent.robot));
  const stopped = robots.filter((r) => r.mode === "estop").length;
  const when = new Date(sent.wall * 1000).toLocaleTimeString();
  $("estop-status").textContent = `e-stop ${sent.id} sent at ${when}: ${stopped}/${robots.length} robots report e-stopped`;
}

// ------------------------------------------------------------------ drawing
function show(doc) {
  state.doc = doc;
  state.frames += 1;
  $("swarm").textContent = doc.swarm;
  $("live").textContent = `${doc.live} live`;
  const w = doc.wind_broadcast || doc.wind_mean;
  $("geo").textContent = `wind ${fmt(Math.hypot(w[0], w[1]))} m/s toward ${fmt(Math.atan2(w[1], w[0]) * 180 / Math.PI, 0)}°` +
    (doc.wind_broadcast ? " (broadcast)" : " (mean measured)") +
    ` · D1 ${fmt(doc.d1_m)} m · Δd ${fmt(doc.delta_d_m)} m` +
    ` · formation error ${doc.formation_error === null ? "-" : fmt(doc.formation_error, 3)}`;
  for (const r of doc.robots) {
    if (r.detection && r.pose) {
      const last = state.detections[state.detections.length - 1];
      if (!last || Math.hypot(last[0] - r.pose[0], last[1] - r.pose[1]) > 0.05) state.detections.push([r.pose[0], r.pose[1]]);
    }
  }
  if (state.detections.length > 2000) state.detections.splice(0, state.detections.length - 2000);
  drawMap(doc);
  drawError(doc.formation_error_series);
  fillTable(doc);
  fillEvents(doc.events);
  const drops = Object.entries(doc.console_drops || {});
  $("drops").textContent = drops.length ? "skipped malformed messages: " + drops.map(([k, v]) => `${k}=${v}`).join(", ") : "";
  updateEstopStatus();
}

function fitCanvas(canvas) {
  const dpr = window.devicePixelRatio || 1;
  const w = canvas.clientWidth, h = canvas.clientHeight;
  if (canvas.width !== Math.round(w * dpr) || canvas.height !== Math.round(h * dpr)) {
    canvas.width = Math.round(w * dpr);
    canvas.height = Math.round(h * dpr);
  }
  const ctx = canvas.getContext("2d");
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  return [ctx, w, h];
}

function bounds(doc) {
  if (state.arena) return { x0: 0, x1: state.arena.width, y0: 0, y1: state.arena.height };
  const pts = doc.robots.filter((r) => r.pose).map((r) => r.pose);
  if (!pts.length) return state.view || { x0: 0, x1: 10, y0: 0, y1: 10 };
  const pad = Math.max(1.5, doc.delta_d_m || 1);
  const b = { x0: Math.min(...pts.map((p) => p[0])) - pad, x1: Math.max(...pts.map((p) => p[0])) + pad,
              y0: Math.min(...pts.map((p) => p[1])) - pad, y1: Math.max(...pts.map((p) => p[1])) + pad };
  if (state.view) {  // grow at once, shrink slowly: the picture does not jump about
    const k = 0.05, v = state.view;
    b.x0 = Math.min(b.x0, v.x0 + k * (b.x0 - v.x0)); b.y0 = Math.min(b.y0, v.y0 + k * (b.y0 - v.y0));
    b.x1 = Math.max(b.x1, v.x1 + k * (b.x1 - v.x1)); b.y1 = Math.max(b.y1, v.y1 + k * (b.y1 - v.y1));
  }
  return b;
}

function drawMap(doc) {
  const [ctx, W, H] = fitCanvas($("map"));
  const b = state.view = bounds(doc);
  const s = Math.min((W - 20) / (b.x1 - b.x0), (H - 20) / (b.y1 - b.y0));
  const ox = (W - s * (b.x1 - b.x0)) / 2, oy = (H - s * (b.y1 - b.y0)) / 2;
  const X = (x) => ox + s * (x - b.x0), Y = (y) => H - oy - s * (y - b.y0);   // y up (REP 103)
  ctx.clearRect(0, 0, W, H);

  // grid every metre (or coarser)
  const step = Math.pow(10, Math.ceil(Math.log10(40 / s)));
  const vx0 = b.x0 - ox / s, vx1 = b.x1 + ox / s, vy0 = b.y0 - oy / s, vy1 = b.y1 + oy / s;  // the whole canvas
  ctx.strokeStyle = "#eef0f4"; ctx.lineWidth = 1; ctx.beginPath();
  for (let x = Math.ceil(vx0 / step) * step; x <= vx1; x += step) { ctx.moveTo(X(x), Y(vy0)); ctx.lineTo(X(x), Y(vy1)); }
  for (let y = Math.ceil(vy0 / step) * step; y <= vy1; y += step) { ctx.moveTo(X(vx0), Y(y)); ctx.lineTo(X(vx1), Y(y)); }
  ctx.stroke();
  ctx.fillStyle = "#99a"; ctx.font = "10px system-ui";
  ctx.fillText(`grid ${step} m`, 6, H - 6);

  if (state.arena) {
    ctx.strokeStyle = "#30343c"; ctx.lineWidth = 2; ctx.beginPath();
    for (const [x0, y0, x1, y1] of state.arena.segments) { ctx.moveTo(X(x0), Y(y0)); ctx.lineTo(X(x1), Y(y1)); }
    ctx.stroke();
    if (state.arena.source) {
      const [sx, sy] = state.arena.source;
      ctx.fillStyle = "#f29100"; ctx.beginPath(); ctx.arc(X(sx), Y(sy), 7, 0, 2 * Math.PI); ctx.fill();
      ctx.fillStyle = "#6b4100"; ctx.fillText("source", X(sx) + 9, Y(sy) + 4);
    }
  }

  // where detections happened
  ctx.fillStyle = "rgba(224, 38, 27, 0.55)";
  for (const [x, y] of state.detections) { ctx.beginPath(); ctx.arc(X(x), Y(y), 2.5, 0, 2 * Math.PI); ctx.fill(); }

  const byId = Object.fromEntries(doc.robots.map((r) => [r.robot, r]));
  ctx.strokeStyle = "#9aa6c0"; ctx.lineWidth = 1.5; ctx.beginPath();
  for (const [a, c] of doc.links) {
    const p = byId[a].pose, q = byId[c].pose;
    ctx.moveTo(X(p[0]), Y(p[1])); ctx.lineTo(X(q[0]), Y(q[1]));
  }
  ctx.stroke();

  const maxGas = Math.max(1e-12, ...doc.robots.map((r) => r.gas || 0));
  const size = Math.max(8, Math.min(16, s * 0.12));
  for (const r of doc.robots) {
    if (!r.pose) continue;
    const [x, y, th] = r.pose, px = X(x), py = Y(y);
    const stale = !r.alive || (r.last_heard_s !== null && r.last_heard_s > 3);
    if (r.gas > 0) {  // gas reading: a halo relative to the strongest reading now
      ctx.fillStyle = `rgba(242, 145, 0, ${0.35 * Math.sqrt(r.gas / maxGas)})`;
      ctx.beginPath(); ctx.arc(px, py, size * 1.8, 0, 2 * Math.PI); ctx.fill();
    }
    if (r.wind) {
      const wl = Math.min(3 * size, size * Math.hypot(r.wind[0], r.wind[1]));
      const wa = Math.atan2(r.wind[1], r.wind[0]);
      arrow(ctx, px, py, px + wl * Math.cos(wa), py - wl * Math.sin(wa), "#1a9a40", 1.5, 5);
    }
    ctx.save(); ctx.translate(px, py); ctx.rotate(-th);
    ctx.beginPath(); ctx.moveTo(size, 0); ctx.lineTo(-size * 0.7, size * 0.6); ctx.lineTo(-size * 0.4, 0); ctx.lineTo(-size * 0.7, -size * 0.6);
    ctx.closePath();
    ctx.fillStyle = stale ? "#fff" : r.mode === "estop" ? "#b0006e" : r.mode === "running" ? "#2361d9" : "#8f98a8";
    ctx.fill();
    ctx.setLineDash(stale ? [3, 2] : []); ctx.strokeStyle = "#223"; ctx.lineWidth = 1; ctx.stroke();
    ctx.restore();
    if (r.detection) { ctx.strokeStyle = "#e0261b"; ctx.lineWidth = 2.5; ctx.beginPath(); ctx.arc(px, py, size * 1.35, 0, 2 * Math.PI); ctx.stroke(); }
    ctx.fillStyle = "#223"; ctx.font = "11px system-ui"; ctx.fillText(r.robot, px + size + 3, py - size);
  }

  // the overall wind, top right
  const w = doc.wind_broadcast || doc.wind_mean, sp = Math.hypot(w[0], w[1]);
  if (sp > 0) {
    const cx = W - 60, cy = 44, a = Math.atan2(w[1], w[0]);
    ctx.fillStyle = "rgba(255,255,255,0.85)"; ctx.fillRect(cx - 50, cy - 36, 100, 72);
    arrow(ctx, cx - 30 * Math.cos(a), cy + 30 * Math.sin(a), cx + 30 * Math.cos(a), cy - 30 * Math.sin(a), "#1a9a40", 3, 10);
    ctx.fillStyle = "#1a6b30"; ctx.font = "11px system-ui"; ctx.fillText(`wind ${fmt(sp)} m/s`, cx - 42, cy + 32);
  }
}

function arrow(ctx, x0, y0, x1, y1, color, width, head) {
  const a = Math.atan2(y1 - y0, x1 - x0);
  ctx.strokeStyle = color; ctx.fillStyle = color; ctx.lineWidth = width;
  ctx.beginPath(); ctx.moveTo(x0, y0); ctx.lineTo(x1, y1); ctx.stroke();
  ctx.beginPath(); ctx.moveTo(x1, y1);
  ctx.lineTo(x1 - head * Math.cos(a - 0.4), y1 - head * Math.sin(a - 0.4));
  ctx.lineTo(x1 - head * Math.cos(a + 0.4), y1 - head * Math.sin(a + 0.4));
  ctx.closePath(); ctx.fill();
}

function drawError(series) {
  const [ctx, W, H] = fitCanvas($("err"));
  ctx.clearRect(0, 0, W, H);
  ctx.fillStyle = "#99a"; ctx.font = "10px system-ui";
  if (!series || series.length < 2) { ctx.fillText("waiting for two robots with a pose and a wind…", 8, 16); return; }
  const floor = 1e-3, lg = (v) => Math.log10(Math.max(v, floor));
  const t0 = series[0][0], t1 = series[series.length - 1][0];
  let lo = Math.min(...series.map((p) => lg(p[1]))), hi = Math.max(...series.map((p) => lg(p[1])));
  lo = Math.floor(lo); hi = Math.max(lo + 1, Math.ceil(hi));
  const L = 34, R = 6, T = 6, B = 16;
  const X = (t) => L + (W - L - R) * (t - t0) / Math.max(1e-9, t1 - t0), Y = (v) => H - B - (H - T - B) * (lg(v) - lo) / (hi - lo);
  ctx.strokeStyle = "#e3e6ee"; ctx.lineWidth = 1;
  for (let e = lo; e <= hi; e++) {
    ctx.beginPath(); ctx.moveTo(L, Y(10 ** e)); ctx.lineTo(W - R, Y(10 ** e)); ctx.stroke();
    ctx.fillText(`1e${e}`, 2, Y(10 ** e) + 3);
  }
  ctx.fillText(`${fmt(t1 - t0, 0)} s`, W - 40, H - 3);
  ctx.strokeStyle = "#2361d9"; ctx.lineWidth = 1.5; ctx.beginPath();
  series.forEach(([t, v], i) => (i ? ctx.lineTo(X(t), Y(v)) : ctx.moveTo(X(t), Y(v))));
  ctx.stroke();
}

function battery(b) {
  if (!b) return "-";
  if (isFinite(b.percent)) return `${fmt(b.percent, 0)}%`;
  if (isFinite(b.voltage_v)) return `${fmt(b.voltage_v, 1)} V`;
  return "-";
}

function fillTable(doc) {
  const body = $("robots").tBodies[0];
  const rows = doc.robots.map((r) => {
    const cls = [r.alive ? "" : "lost", r.mode === "estop" ? "estop" : "", r.detection ? "det" : ""].join(" ");
    const mode = r.mode === "running" && r.moving_allowed === false ? "running (held)" : r.mode;
    return `<tr class="${cls}" data-robot="${esc(r.robot)}"><td>${esc(r.robot)}</td><td class="mode">${esc(mode)}</td>` +
      `<td>${r.pose ? fmt(r.pose[0]) + ", " + fmt(r.pose[1]) : "-"}</td><td>${r.gas === null ? "-" : Number(r.gas).toPrecision(3)}</td>` +
      `<td class="det">${r.detection === null ? "-" : r.detection ? "YES" : "no"}</td>` +
      `<td class="faults">${esc((r.faults || []).join(", ")) || "-"}</td><td>${battery(r.battery)}</td>` +
      `<td>${r.dropped_messages === null ? "-" : r.dropped_messages}</td><td>${r.last_heard_s === null ? "-" : fmt(r.last_heard_s, 1) + " s"}</td>` +
      `<td>${r.alive ? `<button class="small" data-estop="${esc(r.robot)}" title="e-stop ${esc(r.robot)}">E-STOP</button>` : ""}</td></tr>`;
  });
  body.innerHTML = rows.join("");
}

function fillEvents(events) {
  const list = $("events");
  list.innerHTML = events.slice().reverse().map((e) =>
    `<li class="${esc(e.kind)}">${new Date(e.wall * 1000).toLocaleTimeString()} <b>${esc(e.robot)}</b> ${esc(e.kind)}` +
    `${e.detail ? ": " + esc(e.detail) : ""}</li>`).join("");
}

function esc(text) {
  return String(text).replace(/[&<>"']/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" }[c]));
}

// ------------------------------------------------------------------ start
$("estop-all").addEventListener("click", () => estop(null));
$("robots").addEventListener("click", (ev) => {
  const robot = ev.target && ev.target.getAttribute && ev.target.getAttribute("data-estop");
  if (robot) estop(robot);
});
window.addEventListener("resize", () => state.doc && show(state.doc));
loadArena().then(connect);
