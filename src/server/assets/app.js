// tendonscope dashboard: one WebSocket (50 Hz), three uPlot charts (one unit each)
// over a 10 s window with a minute kept for pausing and scrolling back, tension bars
// with limits and slack marked, an alarm banner (and optional sound), a three.js view
// of the fitted arc and its tendons, the overlay image; reconnects on loss.
"use strict";
const WINDOW_S = 10, KEEP_S = 60, HZ = 50;
const COLOURS = ["#2f6fdf", "#e07b00", "#1f9d55", "#c0392b", "#8e44ad", "#16a085", "#7f8c8d", "#d35400", "#2c3e50", "#27ae60", "#f39c12", "#9b59b6"];
const $ = (id) => document.getElementById(id);
// The access token the page was opened with (?token=…), carried by every request.
const TOKEN = new URLSearchParams(location.search).get("token");
const withToken = (url) => TOKEN ? `${url}${url.includes("?") ? "&" : "?"}token=${encodeURIComponent(TOKEN)}` : url;

const ui = { n: 0, robot: null, limits: null, charts: null, bars: [], buf: null, paused: false, pausedAt: 0, back: 0 };
let received = 0, lastRateAt = performance.now(), reconnectDelay = 500, latest = null, view3d = null;

function setupTendons(count) {
  ui.n = count;
  const box = $("tension-bars");
  box.innerHTML = "";
  ui.bars = [];
  for (let i = 0; i < count; i++) {
    const row = document.createElement("div");
    row.className = "bar";
    row.dataset.tendon = String(i + 1);
    row.innerHTML = `<span style="color:${COLOURS[i % COLOURS.length]}">tendon ${i + 1}</span><div class="track"><div class="fill"></div><div class="limit"></div><span class="slack-tag">SLACK</span></div><span class="val">–</span>`;
    box.appendChild(row);
    ui.bars.push(row);
  }
  const mk = (el, names, unit) => new uPlot({
    width: Math.min(el.parentElement.clientWidth - 20, 900), height: 170,
    scales: { x: { time: false } },
    axes: [{ label: "time (s since the page connected)" }, { label: unit }],
    series: [{ label: "t" }].concat(names.map((nm, i) => ({ label: nm, stroke: COLOURS[i % COLOURS.length], width: 1.5 }))),
  }, [[]].concat(names.map(() => [])), el);
  for (const id of ["chart-tensions", "chart-angles", "chart-length"]) $(id).innerHTML = "";
  ui.charts = {
    tensions: mk($("chart-tensions"), Array.from({ length: count }, (_, i) => `T${i + 1}`), "N"),
    angles: mk($("chart-angles"), ["θ", "ϕ"], "deg"),
    length: mk($("chart-length"), ["Lc"], "mm"),
  };
  ui.buf = { t: [], tensions: Array.from({ length: count }, () => []), theta: [], phi: [], len: [] };
}

// What the display shows of a message: the smoothed shape when the server smooths.
function shown(m) {
  const s = m.smoothed;
  if (s && s.tensions_n) return { theta: s.theta_deg, phi: s.phi_deg, length: s.length_mm, tensions: s.tensions_n };
  return { theta: m.theta_deg, phi: m.phi_deg, length: m.length_mm, tensions: m.tensions_n };
}

function drawBars(m, v, alarmed) {
  const maxLimit = Math.max(0, ...(ui.limits ? ui.limits.per_tendon.map((l) => l.max_tension_n || 0) : [0]));
  const scale = Math.max(1, maxLimit * 1.1, ...v.tensions.map(Math.abs));
  v.tensions.forEach((t, i) => {
    const row = ui.bars[i], sd = m.tension_sd_n ? m.tension_sd_n[i] : 0, slack = t < 0;
    row.classList.toggle("slack", slack);
    row.classList.toggle("alarm", alarmed.has(i + 1));
    // A slack tendon pulls nothing: its bar is empty, the slack is said in words.
    row.querySelector(".fill").style.width = slack ? "0%" : (t / scale * 100).toFixed(1) + "%";
    row.querySelector(".val").textContent = slack ? `slack (${t.toFixed(2)})` : `${t.toFixed(2)} ±${sd.toFixed(2)}`;
    const lim = ui.limits && ui.limits.per_tendon[i] && ui.limits.per_tendon[i].max_tension_n;
    const mark = row.querySelector(".limit");
    mark.style.display = lim ? "block" : "none";
    if (lim) mark.style.left = (lim / scale * 100).toFixed(1) + "%";
  });
}

const KIND_TEXT = { max_tension: "over its limit", min_tension: "near slack", rate: "changing too fast" };

function drawAlarms(alarms) {
  const banner = $("alarm-banner");
  banner.classList.toggle("on", alarms.length > 0);
  banner.textContent = alarms.map((a) => `TENDON ${a.tendon} ${KIND_TEXT[a.kind] || a.kind} since ${a.since_s.toFixed(2)} s`).join(" · ");
}

let audio = null;
function beep() {
  if (!$("sound").checked) return;
  try {
    audio = audio || new AudioContext();
    const o = audio.createOscillator(), g = audio.createGain();
    o.frequency.value = 880; g.gain.value = 0.2;
    o.connect(g); g.connect(audio.destination);
    o.start(); o.stop(audio.currentTime + 0.25);
  } catch (e) { console.warn("no sound:", e); }
}

function onEvent(e) {
  const li = document.createElement("li");
  li.textContent = `${e.time_s.toFixed(3)} s · tendon ${e.tendon} ${e.kind} ${e.event} (${e.value.toFixed(2)} vs ${e.limit.toFixed(2)})`;
  li.className = e.event;
  const list = $("events");
  list.prepend(li);
  while (list.children.length > 50) list.lastChild.remove();
  if (e.event === "raised") beep();
}

// Charts run on the time each frame was captured, from the page's first message:
// monotonic even when a replay loops, and what "the last minute" means to an operator.
let t0 = null;
function record(capturedMs, v) {
  const b = ui.buf;
  t0 = t0 === null ? capturedMs : t0;
  const t = (capturedMs - t0) / 1000;
  b.t.push(t); v.tensions.forEach((x, i) => b.tensions[i].push(x));
  b.theta.push(v.theta); b.phi.push(v.phi === null ? null : v.phi); b.len.push(v.length);
  const cut = b.t.findIndex((x) => x >= t - KEEP_S);
  if (cut > 0) {
    b.t.splice(0, cut); b.tensions.forEach((s) => s.splice(0, cut)); b.theta.splice(0, cut); b.phi.splice(0, cut); b.len.splice(0, cut);
  }
}

function onMessage(m) {
  if (m.event) { onEvent(m); return; }
  received++;
  latest = m;
  if (m.tensions_n && m.tensions_n.length !== ui.n) setupTendons(m.tensions_n.length);
  drawAlarms(m.alarms || []);
  if (ui.paused) return;
  const st = $("status");
  st.textContent = m.status;
  st.className = "pill " + (m.status === "ok" ? "ok" : "warn");
  $("latency").textContent = (Date.now() - m.captured_unix_ms).toFixed(1);
  $("smoothing").hidden = !m.smoothed;
  if (m.status !== "ok") return;
  const v = shown(m);
  $("theta").textContent = v.theta.toFixed(2);
  $("phi").textContent = v.phi === null ? "undef." : v.phi.toFixed(1);
  $("length").textContent = v.length.toFixed(2);
  drawBars(m, v, new Set((m.alarms || []).map((a) => a.tendon)));
  record(m.captured_unix_ms, v);
  if (view3d) view3d.update(v);
}

// The window shown: the last 10 s, or, paused, 10 s ending `back` seconds earlier.
function windowEnd() {
  const b = ui.buf;
  if (!b || !b.t.length) return 0;
  return (ui.paused ? ui.pausedAt : b.t[b.t.length - 1]) - ui.back;
}

function redraw() {
  const b = ui.buf;
  if (ui.charts && b.t.length) {
    const end = windowEnd(), scale = { min: end - WINDOW_S, max: end };
    if (!ui.paused || !ui.drawnPaused) {
      ui.charts.tensions.setData([b.t].concat(b.tensions), false);
      ui.charts.angles.setData([b.t, b.theta, b.phi], false);
      ui.charts.length.setData([b.t, b.len], false);
      ui.drawnPaused = ui.paused;
    }
    for (const c of Object.values(ui.charts)) c.setScale("x", scale);
  }
  const now = performance.now();
  if (now - lastRateAt > 1000) {
    $("fps").textContent = (received * 1000 / (now - lastRateAt)).toFixed(0);
    received = 0; lastRateAt = now;
  }
  if (view3d) view3d.render();
  requestAnimationFrame(redraw);
}

function setPaused(p) {
  ui.paused = p;
  ui.drawnPaused = false;
  ui.pausedAt = ui.buf && ui.buf.t.length ? ui.buf.t[ui.buf.t.length - 1] : 0;
  $("pause").textContent = p ? "Resume" : "Pause";
  $("pause").classList.toggle("paused", p);
  $("scroll").disabled = !p;
  if (!p) { ui.back = 0; $("scroll").value = "0"; $("scroll-s").textContent = "0"; }
}

function connect() {
  const ws = new WebSocket(withToken(`ws://${location.host}/api/v1/stream?hz=${HZ}`));
  ws.onopen = () => { $("conn").textContent = "LIVE"; $("conn").className = "pill ok"; reconnectDelay = 500; };
  ws.onmessage = (e) => { try { onMessage(JSON.parse(e.data)); } catch (err) { console.error(err); } };
  ws.onclose = () => {
    $("conn").textContent = `DISCONNECTED — retrying in ${(reconnectDelay / 1000).toFixed(1)} s`;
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

// The constant-curvature arc in the base frame (z along the rest axis), with the
// frame at s: tangent, in-plane normal and binormal.
function arcFrame(thRad, phRad, lengthMm, s) {
  const a = thRad * s / lengthMm, d = [Math.cos(phRad), Math.sin(phRad), 0], bn = [-Math.sin(phRad), Math.cos(phRad), 0];
  const radial = Math.abs(a) < 1e-6 ? s * a / 2 : s * (1 - Math.cos(a)) / a;
  const axial = Math.abs(a) < 1e-6 ? s : s * Math.sin(a) / a;
  const p = [radial * d[0], radial * d[1], axial];
  const nrm = [Math.cos(a) * d[0], Math.cos(a) * d[1], -Math.sin(a)];
  return { p, nrm, bn };
}

async function setup3d(robot) {
  const THREE = await import(withToken("/assets/three.module.min.js"));
  const el = $("view3d");
  const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
  renderer.setSize(el.clientWidth, el.clientHeight);
  renderer.setClearColor(0xfafbfc);
  el.appendChild(renderer.domElement);
  const scene = new THREE.Scene();
  const L = robot.length_mm, R = robot.outer_radius_mm, Ra = robot.tendon_offset_mm;
  // Base frame z up the screen: the camera looks from the side and a little above.
  const camera = new THREE.PerspectiveCamera(40, el.clientWidth / el.clientHeight, 1, 10 * L);
  camera.up.set(0, 0, 1);
  camera.position.set(1.25 * L, -0.95 * L, 0.95 * L);
  camera.lookAt(0, 0, 0.4 * L);
  scene.add(new THREE.AmbientLight(0xffffff, 0.6));
  const sun = new THREE.DirectionalLight(0xffffff, 1.2);
  sun.position.set(L, -L, 2 * L);
  scene.add(sun);
  const grid = new THREE.GridHelper(2 * L, 8, 0xb0b6c0, 0xdde1e6);
  grid.rotation.x = Math.PI / 2;
  scene.add(grid);
  scene.add(new THREE.AxesHelper(0.3 * L));
  const mount = new THREE.Mesh(new THREE.CylinderGeometry(2 * R, 2 * R, 4, 32), new THREE.MeshStandardMaterial({ color: 0x555b66 }));
  mount.rotation.x = Math.PI / 2; mount.position.z = -2;
  scene.add(mount);
  const bodyMat = new THREE.MeshStandardMaterial({ color: 0x9fb4d8, transparent: true, opacity: 0.55 });
  let body = null;
  const tendons = Array.from({ length: robot.tendons }, (_, i) => {
    const line = new THREE.Line(new THREE.BufferGeometry(), new THREE.LineBasicMaterial({ color: COLOURS[i % COLOURS.length], linewidth: 2 }));
    scene.add(line);
    return line;
  });
  const K = 40;
  return {
    update(v) {
      const th = v.theta * Math.PI / 180, ph = (v.phi || 0) * Math.PI / 180, len = v.length;
      const frames = Array.from({ length: K + 1 }, (_, k) => arcFrame(th, ph, len, len * k / K));
      const centre = new THREE.CatmullRomCurve3(frames.map((f) => new THREE.Vector3(...f.p)));
      if (body) { scene.remove(body); body.geometry.dispose(); }
      body = new THREE.Mesh(new THREE.TubeGeometry(centre, K, R, 16, false), bodyMat);
      scene.add(body);
      tendons.forEach((line, i) => {
        const beta = 2 * Math.PI * i / robot.tendons, x0 = Ra * Math.cos(beta), y0 = Ra * Math.sin(beta);
        const cd = x0 * Math.cos(ph) + y0 * Math.sin(ph), cb = -x0 * Math.sin(ph) + y0 * Math.cos(ph);
        const pts = frames.map((f) => new THREE.Vector3(
          f.p[0] + cd * f.nrm[0] + cb * f.bn[0], f.p[1] + cd * f.nrm[1] + cb * f.bn[1], f.p[2] + cd * f.nrm[2] + cb * f.bn[2]));
        line.geometry.setFromPoints(pts);
      });
      this.dirty = true;
    },
    render() { if (this.dirty) { renderer.render(scene, camera); this.dirty = false; } },
    dirty: true,
  };
}

// For the console and the browser test.
window.dashboard = { ui, windowEnd };
$("pause").addEventListener("click", () => setPaused(!ui.paused));
$("scroll").addEventListener("input", (e) => {
  const span = ui.buf && ui.buf.t.length ? ui.pausedAt - ui.buf.t[0] : 0;
  ui.back = Math.min(parseFloat(e.target.value), Math.max(0, span));
  $("scroll-s").textContent = ui.back.toFixed(1);
});

fetch(withToken("/api/v1/robot")).then((r) => r.json()).then(async (r) => {
  ui.robot = r.robot; ui.limits = r.limits;
  $("robot").textContent = `${r.robot.name} · ${r.robot.tendons} tendons · ${r.source}`;
  setupTendons(r.robot.tendons);
  try { view3d = await setup3d(r.robot); if (latest && latest.status === "ok") view3d.update(shown(latest)); }
  catch (e) { console.error("3-D view unavailable:", e); $("view3d").textContent = "3-D view unavailable: " + e; }
}).catch(() => setupTendons(4));
connect();
refreshCamera();
requestAnimationFrame(redraw);
