// Browser test of the dashboard: starts `tendonscope serve` on the sweep with a 12 N
// limit on an ephemeral port, opens the page in Debian's headless Chromium
// (playwright-core), checks that the values update, the three charts and the 3-D view
// draw, slack bars sit at zero, the alarm banner comes and goes with the crossings,
// pause and scroll-back hold the charts, the camera overlay loads and the page
// reconnects after a server restart; keeps screenshots as artefacts.
import { chromium } from "playwright-core";
import { spawn } from "node:child_process";
import { mkdirSync } from "node:fs";
import path from "node:path";
import { fileURLToPath } from "node:url";

const root = path.resolve(path.dirname(fileURLToPath(import.meta.url)), "../..");
const bin = process.env.TENDONSCOPE_BIN || path.join(root, "target/debug/tendonscope");
const shots = path.join(root, "target/browser");
mkdirSync(shots, { recursive: true });

// The service runs with a token, as it must off loopback: the page carries it.
const TOKEN = "browser-test-token";

function startServer(bind) {
  return new Promise((resolve, reject) => {
    const p = spawn(bin, ["serve", "--bind", bind, "--token", TOKEN, "--max-tension-n", "12", "--source", path.join(root, "fixtures/sweep")], { cwd: root });
    let out = "";
    const timer = setTimeout(() => reject(new Error("server did not start: " + out)), 60000);
    p.stdout.on("data", (d) => {
      out += d;
      const m = out.match(/http:\/\/([0-9.]+:\d+)\//);
      if (m) { clearTimeout(timer); resolve({ proc: p, addr: m[1] }); }
    });
    p.stderr.on("data", (d) => { out += d; });
    p.on("exit", (c) => reject(new Error(`server exited ${c}: ${out}`)));
  });
}

function check(cond, what) {
  if (!cond) throw new Error("FAILED: " + what);
  console.log("ok -", what);
}

const sleep = (ms) => new Promise((r) => setTimeout(r, ms));
let server = await startServer("127.0.0.1:0");
const browser = await chromium.launch({
  executablePath: process.env.CHROMIUM || "/usr/bin/chromium",
  args: ["--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"],
});
let failed = false;
try {
  const page = await browser.newPage({ viewport: { width: 1400, height: 1000 } });
  const errors = [];
  page.on("pageerror", (e) => errors.push(String(e)));
  const bare = await fetch(`http://${server.addr}/api/v1/robot`);
  check(bare.status === 401, `no token: 401 (${bare.status})`);
  const health = await fetch(`http://${server.addr}/health`);
  check(health.status === 200, `/health needs no token (${health.status})`);
  await page.goto(`http://${server.addr}/?token=${TOKEN}`);
  await page.waitForFunction(() => document.getElementById("status").textContent === "ok", null, { timeout: 20000 });
  check(true, "status shows ok");
  await page.waitForFunction(() => document.getElementById("conn").textContent === "LIVE");
  check(true, "connection shows live");
  // Sampled until three different readings have been shown (no time bound but the
  // wait's own: a loaded machine only makes it slower).
  const seen = new Set();
  for (let i = 0; i < 400 && seen.size < 3; i++) {
    seen.add(`${await page.textContent("#theta")}/${await page.textContent("#phi")}`);
    await sleep(50);
  }
  check(seen.size >= 3, `θ/ϕ update (${[...seen].slice(0, 6).join(", ")} …)`);
  const bars = await page.$$eval("#tension-bars .bar", (b) => b.length);
  check(bars === 4, `four tension bars (${bars})`);
  const vals = await page.$$eval("#tension-bars .val", (v) => v.map((x) => x.textContent));
  check(vals.every((v) => /-?\d+\.\d\d/.test(v)), `tension values shown: ${vals.join(" | ")}`);
  // The rate is shown once a second has been counted; the first count may cover
  // the page's start-up (a partial second on a loaded machine): wait for a real one.
  const rateOk = await page.waitForFunction(() => parseFloat(document.getElementById("fps").textContent) > 5, null, { timeout: 15000 })
    .then(() => true, () => false);
  const rate = parseFloat(await page.textContent("#fps"));
  check(rateOk && rate > 5, `message rate shown (${rate} Hz)`);
  // One chart per unit: uPlot canvases with drawn (non-blank) pixels.
  const inked = await page.evaluate(() => ["chart-tensions", "chart-angles", "chart-length"].map((id) => {
    let best = 0;
    for (const c of document.getElementById(id).querySelectorAll("canvas")) {
      const d = c.getContext("2d").getImageData(0, 0, c.width, c.height).data;
      let n = 0;
      for (let i = 3; i < d.length; i += 4) if (d[i] > 0) n++;
      best = Math.max(best, n);
    }
    return best;
  }));
  check(inked.every((n) => n > 500), `three charts draw (${inked.join(", ")} inked pixels)`);
  const units = await page.$$eval("main h2", (h) => h.map((x) => x.textContent).filter((t) => /\((N|deg|mm)\)$/.test(t)));
  check(units.length === 3, `one chart per unit: ${units.join(" | ")}`);
  // The 3-D view: a WebGL canvas with the tube drawn (pixels far from the background).
  await page.waitForFunction(() => document.querySelector("#view3d canvas"), null, { timeout: 15000 });
  const drawn = await page.evaluate(() => {
    const gl = document.querySelector("#view3d canvas");
    const c = document.createElement("canvas");
    c.width = gl.width; c.height = gl.height;
    const g = c.getContext("2d");
    g.drawImage(gl, 0, 0);
    const d = g.getImageData(0, 0, c.width, c.height).data;
    let n = 0;
    for (let i = 0; i < d.length; i += 4) if (Math.abs(d[i] - 250) + Math.abs(d[i + 1] - 251) + Math.abs(d[i + 2] - 252) > 60) n++;
    return n / (c.width * c.height);
  });
  check(drawn > 0.02, `3-D view drawn (${(100 * drawn).toFixed(1)} % of its pixels)`);
  // The alarm banner: tendons 3 and 4 cross 12 N once per 1 s loop of the sweep.
  // Read in the same evaluation that sees it on: an alarm lasts 0.15–0.26 s.
  const seenOn = await page.waitForFunction(() => {
    const b = document.getElementById("alarm-banner");
    if (!b.classList.contains("on") || !b.textContent) return null;
    return { banner: b.textContent, marked: [...document.querySelectorAll("#tension-bars .bar.alarm")].map((x) => x.dataset.tendon) };
  }, null, { timeout: 10000 });
  const { banner, marked } = await seenOn.jsonValue();
  check(/TENDON [34] over its limit/.test(banner) && marked.length > 0 && marked.every((t) => t === "3" || t === "4"),
    `alarm banner shown ("${banner}"), bars marked: ${marked.join(", ")}`);
  const big = await page.$eval("#alarm-banner", (b) => parseFloat(getComputedStyle(b).fontSize));
  const conn = await page.$eval("#conn", (b) => parseFloat(getComputedStyle(b).fontSize));
  check(big >= 28 && conn >= 24, `alarm (${big}px) and connection (${conn}px) readable from afar`);
  await page.screenshot({ path: path.join(shots, "dashboard-alarm.png") });
  await page.waitForFunction(() => !document.getElementById("alarm-banner").classList.contains("on"), null, { timeout: 10000 });
  check(true, "alarm banner cleared after the crossing");
  const events = await page.$$eval("#events li", (l) => l.map((x) => x.className));
  check(events.includes("raised") && events.includes("cleared"), `raise and clear events listed (${events.length})`);
  // Slack tendons: an empty bar and the word, never a long bar.
  const slackHandle = await page.waitForFunction(() => {
    const b = [...document.querySelectorAll("#tension-bars .bar.slack")];
    return b.length ? b.map((x) => [x.querySelector(".fill").style.width, x.querySelector(".val").textContent]) : null;
  }, null, { timeout: 10000 });
  const slack = await slackHandle.jsonValue();
  check(slack.length > 0 && slack.every(([w, v]) => w === "0%" && v.startsWith("slack")), `slack bars at zero (${JSON.stringify(slack)})`);
  // Pause holds the charts' window; scrolling back moves it; resume goes live.
  const xmax = () => page.evaluate(() => window.dashboard.ui.charts.tensions.scales.x.max);
  // At least 3 s charted, so that scrolling back 2 s is not clamped at the start.
  await page.waitForFunction(() => { const t = window.dashboard.ui.buf.t; return t.length && t[t.length - 1] - t[0] > 3; }, null, { timeout: 20000 });
  // Two animation frames: the charts have been redrawn since the last change.
  const redrawn = () => page.evaluate(() => new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r))));
  await page.click("#pause");
  const frozen = await page.textContent("#theta");
  await sleep(400);
  check(await page.textContent("#theta") === frozen && await page.textContent("#pause") === "Resume", `pause holds the display (θ ${frozen})`);
  check(await page.isEnabled("#scroll"), "scroll-back enabled while paused");
  await redrawn();
  const held = await xmax();
  await sleep(300);
  check(await xmax() === held, `paused charts hold their window (ends at ${held.toFixed(2)} s)`);
  await page.$eval("#scroll", (el) => { el.value = "2"; el.dispatchEvent(new Event("input")); });
  await redrawn();
  const moved = held - await xmax();
  check(Math.abs(moved - 2) < 0.01, `scrolling back 2 s moves the window by ${moved.toFixed(3)} s`);
  await page.click("#pause");
  await page.waitForFunction((f) => document.getElementById("theta").textContent !== f, frozen, { timeout: 15000 });
  check(true, "resume goes live again");
  await page.waitForFunction(() => document.getElementById("camera").naturalWidth > 0, null, { timeout: 10000 });
  check(true, "camera overlay image loads");
  await page.screenshot({ path: path.join(shots, "dashboard.png") });
  // Connection loss and reconnection on the same address.
  const addr = server.addr;
  server.proc.kill("SIGTERM");
  await page.waitForFunction(() => document.getElementById("conn").textContent.startsWith("DISCONNECTED"), null, { timeout: 15000 });
  check(true, "connection loss shown");
  server = await startServer(addr);
  await page.waitForFunction(() => document.getElementById("conn").textContent === "LIVE", null, { timeout: 30000 });
  check(true, "reconnected after restart");
  check(errors.length === 0, `no page errors (${errors.join("; ")})`);
  await page.screenshot({ path: path.join(shots, "dashboard-reconnected.png") });
} catch (e) {
  console.error(e);
  failed = true;
} finally {
  await browser.close();
  server.proc.kill("SIGTERM");
}
process.exit(failed ? 1 : 0);
