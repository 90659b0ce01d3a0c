// The browser test's driver: `node browser.mjs ws://127.0.0.1:PORT
// [PAGE_PORT]` serves page.html (and the client's modules) from
// http://127.0.0.1:PAGE_PORT (Chromium blocks about:blank from reaching
// local addresses), opens it in Debian's headless Chromium, and waits for
// the page to post what the client saw (exercise.mjs). The page also frames
// probe.html from http://localhost:PAGE_PORT, another origin, which tries
// to open the same socket and posts whether it could. Prints both as JSON;
// exits 1, saying why, when the page failed or saw too little, or the
// probe connected.
import http from "node:http";
import { readFile } from "node:fs/promises";
import { spawn } from "node:child_process";
import { mkdtempSync, rmSync } from "node:fs";
import { tmpdir } from "node:os";
import path from "node:path";
import { fileURLToPath } from "node:url";

const here = path.dirname(fileURLToPath(import.meta.url));
const wsUrl = process.argv[2];
const chromium = process.env.EXOHAL_CHROMIUM ?? "chromium";
const types = { ".html": "text/html", ".js": "text/javascript", ".mjs": "text/javascript" };

const pagePort = Number(process.argv[3] ?? 0);
let resolveResult;
const result = new Promise((resolve) => (resolveResult = resolve));
let resolveProbe;
const probe = new Promise((resolve) => (resolveProbe = resolve));
const server = http.createServer(async (req, res) => {
  const url = new URL(req.url, "http://127.0.0.1");
  if (req.method === "POST" && url.pathname === "/probe-result") {
    let body = "";
    for await (const chunk of req) body += chunk;
    res.end("ok");
    resolveProbe(JSON.parse(body));
    return;
  }
  if (req.method === "POST" && url.pathname === "/result") {
    let body = "";
    for await (const chunk of req) body += chunk;
    res.end("ok");
    resolveResult(JSON.parse(body));
    return;
  }
  // The client's modules import each other without extensions.
  let file = path.join(here, path.normalize(url.pathname));
  if (!file.startsWith(here)) {
    res.writeHead(403).end();
    return;
  }
  for (const candidate of [file, `${file}.js`]) {
    try {
      const data = await readFile(candidate);
      res.writeHead(200, { "content-type": types[path.extname(candidate)] ?? "application/octet-stream" });
      res.end(data);
      return;
    } catch {}
  }
  res.writeHead(404).end();
});
await new Promise((resolve) => server.listen(pagePort, "127.0.0.1", resolve));
const port = server.address().port;
const probeUrl = `http://localhost:${port}/probe.html?ws=${encodeURIComponent(wsUrl)}`;
const page = `http://127.0.0.1:${port}/page.html?ws=${encodeURIComponent(wsUrl)}&probe=${encodeURIComponent(probeUrl)}`;
const profile = mkdtempSync(path.join(tmpdir(), "exohal-chromium-"));
const browser = spawn(
  chromium,
  [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    `--user-data-dir=${profile}`,
    page,
  ],
  // Its own process group, so that its helpers go with it.
  { stdio: ["ignore", "ignore", "pipe"], detached: true },
);
let browserLog = "";
browser.stderr.on("data", (d) => (browserLog += d));
const timeout = setTimeout(() => resolveResult({ ok: false, error: `no result within 60 s\n${browserLog.slice(-2000)}` }), 60000);
const outcome = await result;
clearTimeout(timeout);
const probed = await Promise.race([
  probe,
  new Promise((resolve) => setTimeout(() => resolve({ opened: null, why: "the probe frame posted nothing" }), 15000)),
]);
outcome.probe = probed;
const exited = new Promise((resolve) => browser.on("exit", resolve));
try {
  process.kill(-browser.pid, "SIGTERM");
} catch {}
await Promise.race([exited, new Promise((resolve) => setTimeout(resolve, 5000))]);
try {
  process.kill(-browser.pid, "SIGKILL");
} catch {}
server.close();
// A helper may still be writing the profile a moment after the group is
// told to go: cleaning up is not what this test checks.
try {
  rmSync(profile, { recursive: true, force: true, maxRetries: 10, retryDelay: 200 });
} catch (e) {
  console.error(`note: left ${profile}: ${e.message}`);
}

const failures = [];
if (!outcome.ok) failures.push(outcome.error);
const report = outcome.report ?? {};
if (outcome.ok) {
  if (report.protocol !== "foxglove.sdk.v1") failures.push(`subprotocol ${report.protocol}`);
  if (!((report.counts?.["/tick"] ?? 0) > 50)) failures.push(`/tick counts ${JSON.stringify(report.counts)}`);
  if (!((report.counts?.["/camera"] ?? 0) > 0)) failures.push("no /camera frame");
  const within = report.steps.find((s) => s.id === "within");
  if (within?.readBack?.[0]?.value !== 1.5) failures.push(`IS read back ${JSON.stringify(within)}`);
  if (report.calls["/stop"]?.[0]?.accepted !== true) failures.push(`/stop ${JSON.stringify(report.calls["/stop"])}`);
}
if (probed.opened !== false) failures.push(`a page of another origin: ${JSON.stringify(probed)}`);
console.log(JSON.stringify(outcome));
if (failures.length > 0) {
  console.error(`FAILED:\n- ${failures.join("\n- ")}`);
  process.exit(1);
}
