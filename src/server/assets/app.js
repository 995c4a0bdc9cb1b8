// tendonscope dashboard: one WebSocket (50 Hz), uPlot charts over a 10 s window,
// tension bars, two projections of the arc, the overlay image; reconnects on loss.
"use strict";
const WINDOW_S = 10, HZ = 50;
const $ = (id) => document.getElementById(id);
let n = 0, charts = null, series = null, bars = [];
let received = 0, lastRateAt = performance.now(), reconnectDelay = 500;
// The access token the page was opened with (?token=…), carried by every request.
const TOKEN = new URLSearchParams(location.search).get("token");
const withToken = (url) => TOKEN ? `${url}${url.includes("?") ? "&" : "?"}token=${encodeURIComponent(TOKEN)}` : url;

function setupTendons(count) {
  n = count;
  const box = $("tension-bars");
  box.innerHTML = "";
  bars = [];
  for (let i = 0; i < n; i++) {
    const row = document.createElement("div");
    row.className = "bar";
    row.innerHTML = `<span>tendon ${i + 1}</span><div class="track"><div class="fill"></div></div><span class="val">–</span>`;
    row.dataset.tendon = String(i + 1);
    box.appendChild(row);
    bars.push(row);
  }
  const colours = ["#2f6fdf", "#e07b00", "#1f9d55", "#c0392b", "#8e44ad", "#16a085", "#7f8c8d", "#d35400", "#2c3e50", "#27ae60", "#f39c12", "#9b59b6"];
  const mk = (el, names, unit) => new uPlot({
    width: Math.min(el.parentElement.clientWidth - 20, 900), height: 200,
    scales: { x: { time: false } },
    axes: [{ label: "time (s)" }, { label: unit }],
    series: [{ label: "t" }].concat(names.map((nm, i) => ({ label: nm, stroke: colours[i % colours.length], width: 1.5 }))),
  }, [[]].concat(names.map(() => [])), el);
  const tn = Array.from({ length: n }, (_, i) => `T${i + 1}`);
  charts = { tensions: mk($("chart-tensions"), tn, "N"), shape: mk($("chart-shape"), ["θ", "ϕ", "Lc−150"], "deg / mm") };
  series = { t: [], tensions: Array.from({ length: n }, () => []), theta: [], phi: [], len: [] };
}

function arcPoints(thetaDeg, phiDeg, lengthMm, k = 40) {
  const th = thetaDeg * Math.PI / 180, ph = phiDeg * Math.PI / 180, pts = [];
  for (let i = 0; i <= k; i++) {
    const s = lengthMm * i / k, a = th * s / lengthMm;
    const radial = Math.abs(a) < 1e-6 ? s * a / 2 : s * (1 - Math.cos(a)) / a;
    const axial = Math.abs(a) < 1e-6 ? s : s * Math.sin(a) / a;
    pts.push([radial * Math.cos(ph), radial * Math.sin(ph), axial]);
  }
  return pts;
}

function drawProjection(canvas, pts, axis) {
  const g = canvas.getContext("2d"), w = canvas.width, h = canvas.height, sc = h / 180;
  g.clearRect(0, 0, w, h);
  g.strokeStyle = "#bbb"; g.beginPath(); g.moveTo(w / 2, 0); g.lineTo(w / 2, h); g.stroke();
  g.fillStyle = "#555"; g.fillRect(w / 2 - 10, 0, 20, 8);
  g.strokeStyle = "#2f6fdf"; g.lineWidth = 6; g.lineCap = "round"; g.beginPath();
  pts.forEach((p, i) => { const x = w / 2 + p[axis] * sc, y = 8 + p[2] * sc; if (i) g.lineTo(x, y); else g.moveTo(x, y); });
  g.stroke();
  g.fillStyle = "#4a5468"; g.font = "11px sans-serif"; g.fillText(axis === 0 ? "x →" : "y →", w - 26, h - 6);
}

function onMessage(m) {
  received++;
  if (m.tensions_n && m.tensions_n.length !== n) setupTendons(m.tensions_n.length);
  const st = $("status");
  st.textContent = m.status;
  st.className = "pill " + (m.status === "ok" ? "ok" : "warn");
  $("latency").textContent = (Date.now() - m.captured_unix_ms).toFixed(1);
  if (m.status !== "ok") return;
  $("theta").textContent = m.theta_deg.toFixed(2);
  $("phi").textContent = m.phi_deg === null ? "undef." : m.phi_deg.toFixed(1);
  $("length").textContent = m.length_mm.toFixed(2);
  const tmax = Math.max(1, ...m.tensions_n.map(Math.abs));
  m.tensions_n.forEach((t, i) => {
    const row = bars[i], sd = m.tension_sd_n ? m.tension_sd_n[i] : 0;
    row.classList.toggle("slack", m.slack[i]);
    row.querySelector(".fill").style.width = (Math.max(0, t) / tmax * 100).toFixed(1) + "%";
    row.querySelector(".val").textContent = m.slack[i] ? `slack ${t.toFixed(2)}` : `${t.toFixed(2)} ±${sd.toFixed(2)}`;
  });
  const pts = arcPoints(m.theta_deg, m.phi_deg || 0, m.length_mm);
  drawProjection($("proj-xz"), pts, 0);
  drawProjection($("proj-yz"), pts, 1);
  const t = m.time_s;
  series.t.push(t); m.tensions_n.forEach((v, i) => series.tensions[i].push(v));
  series.theta.push(m.theta_deg); series.phi.push(m.phi_deg === null ? null : m.phi_deg); series.len.push(m.length_mm - 150);
  while (series.t.length && series.t[0] < t - WINDOW_S) {
    series.t.shift(); series.tensions.forEach((s) => s.shift()); series.theta.shift(); series.phi.shift(); series.len.shift();
  }
}

function redraw() {
  if (charts && series.t.length) {
    charts.tensions.setData([series.t].concat(series.tensions));
    charts.shape.setData([series.t, series.theta, series.phi, series.len]);
  }
  const now = performance.now();
  if (now - lastRateAt > 1000) {
    $("fps").textContent = (received * 1000 / (now - lastRateAt)).toFixed(0);
    received = 0; lastRateAt = now;
  }
  requestAnimationFrame(redraw);
}

function connect() {
  const ws = new WebSocket(withToken(`ws://${location.host}/api/v1/stream?hz=${HZ}`));
  ws.onopen = () => { $("conn").textContent = "live"; $("conn").className = "pill ok"; reconnectDelay = 500; };
  ws.onmessage = (e) => { try { onMessage(JSON.parse(e.data)); } catch (err) { console.error(err); } };
  ws.onclose = () => {
    $("conn").textContent = `disconnected — retrying in ${(reconnectDelay / 1000).toFixed(1)} s`;
    $("conn").className = "pill bad";
    setTimeout(connect, reconnectDelay);
    reconnectDelay = Math.min(reconnectDelay * 2, 8000);
  };
}

function refreshCamera() {
  const img = new Image();
  img.onload = () => { $("camera").src = img.src; setTimeout(refreshCamera, 250); };
  img.onerror = () => setTimeout(refreshCamera, 1000);
  img.src = withToken(`/api/v1/frames/latest.jpg?t=${Date.now()}`);
}

fetch(withToken("/api/v1/robot")).then((r) => r.json()).then((r) => {
  $("robot").textContent = `${r.robot.name} · ${r.robot.tendons} tendons · ${r.source}`;
  setupTendons(r.robot.tendons);
}).catch(() => setupTendons(4));
connect();
refreshCamera();
requestAnimationFrame(redraw);
