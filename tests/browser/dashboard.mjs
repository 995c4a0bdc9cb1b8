// Browser test of the dashboard: starts `tendonscope serve` on an ephemeral port,
// opens the page in Debian's headless Chromium (playwright-core), checks that the
// values update, the charts draw, the camera overlay loads and the page reconnects
// after a server restart; keeps a screenshot as an artefact.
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
    const p = spawn(bin, ["serve", "--bind", bind, "--token", TOKEN, "--source", path.join(root, "fixtures/paper-grid")], { cwd: root });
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
  args: ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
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
  await page.waitForFunction(() => document.getElementById("conn").textContent === "live");
  check(true, "connection shows live");
  const seen = new Set();
  for (let i = 0; i < 12; i++) {
    seen.add(`${await page.textContent("#theta")}/${await page.textContent("#phi")}`);
    await sleep(90);
  }
  check(seen.size >= 3, `θ/ϕ update (${[...seen].slice(0, 6).join(", ")} …)`);
  const bars = await page.$$eval("#tension-bars .bar", (b) => b.length);
  check(bars === 4, `four tension bars (${bars})`);
  const vals = await page.$$eval("#tension-bars .val", (v) => v.map((x) => x.textContent));
  check(vals.every((v) => /-?\d+\.\d\d/.test(v)), `tension values shown: ${vals.join(" | ")}`);
  const rate = parseFloat(await page.textContent("#fps"));
  check(rate > 5, `message rate shown (${rate} Hz)`);
  // Charts: uPlot canvases with drawn (non-blank) pixels.
  const inked = await page.evaluate(() => ["chart-tensions", "chart-shape"].map((id) => {
    let best = 0;
    for (const c of document.getElementById(id).querySelectorAll("canvas")) {
      const d = c.getContext("2d").getImageData(0, 0, c.width, c.height).data;
      let n = 0;
      for (let i = 3; i < d.length; i += 4) if (d[i] > 0) n++;
      best = Math.max(best, n);
    }
    return best;
  }));
  check(inked.every((n) => n > 500), `charts draw (${inked.join(", ")} inked pixels)`);
  await page.waitForFunction(() => document.getElementById("camera").naturalWidth > 0, null, { timeout: 10000 });
  check(true, "camera overlay image loads");
  await page.screenshot({ path: path.join(shots, "dashboard.png") });
  // Connection loss and reconnection on the same address.
  const addr = server.addr;
  server.proc.kill("SIGTERM");
  await page.waitForFunction(() => document.getElementById("conn").textContent.startsWith("disconnected"), null, { timeout: 15000 });
  check(true, "connection loss shown");
  server = await startServer(addr);
  await page.waitForFunction(() => document.getElementById("conn").textContent === "live", null, { timeout: 30000 });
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
