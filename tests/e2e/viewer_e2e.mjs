// SPDX-License-Identifier: Apache-2.0
// End-to-end test of the langsvr viewer in headless Chromium (playwright-core, Debian's chromium):
//   1. `langsvr train --serve` on a small procedural room: the page shows the live plot and
//      snapshots, then the trained scene;
//   2. `langsvr serve` on the scene written: the page renders a frame, dragging rotates the view
//      (a new, different image), each channel renders, a text query reports the best match's box
//      (the same box `langsvr query` prints) and heats the image, the matched voxels download as
//      glTF; bad requests get a JSON error.
// Screenshots go to --artifacts. Exit 0 on success, 1 on a failed check, 77 (CTest's skip) when
// Chromium or playwright-core is missing.
//
//   node tests/e2e/viewer_e2e.mjs --langsvr build/tools/langsvr --work DIR --artifacts DIR
import { spawn, execFileSync } from "node:child_process";
import { existsSync, mkdirSync, rmSync, writeFileSync } from "node:fs";
import { join } from "node:path";
import { createInterface } from "node:readline";

const SKIP = 77;
const args = Object.fromEntries(process.argv.slice(2).reduce((pairs, a, i, all) => (a.startsWith("--") ? [...pairs, [a.slice(2), all[i + 1]]] : pairs), []));
const langsvr = args.langsvr;
const work = args.work;
const artifacts = args.artifacts;
const chromiumPath = args.chromium || process.env.LANGSVR_CHROMIUM || "/usr/bin/chromium";
if (!langsvr || !work || !artifacts) {
  console.error("usage: node viewer_e2e.mjs --langsvr PATH --work DIR --artifacts DIR [--chromium PATH]");
  process.exit(2);
}
if (!existsSync(chromiumPath)) {
  console.log(`SKIP: no Chromium at ${chromiumPath} (apt-get install chromium, or scripts/setup.sh --e2e)`);
  process.exit(SKIP);
}
if (Number(process.versions.node.split(".")[0]) < 20) {
  console.log(`SKIP: playwright-core needs Node.js 20 or newer, this is ${process.versions.node}`);
  process.exit(SKIP);
}
let chromium;
try {
  ({ chromium } = await import("playwright-core"));
} catch (e) {
  console.log("SKIP: playwright-core is not installed (cd tests/e2e && npm ci, or scripts/setup.sh --e2e)");
  process.exit(SKIP);
}
rmSync(work, { recursive: true, force: true });  // nothing from an earlier run may pass a check
rmSync(artifacts, { recursive: true, force: true });
mkdirSync(work, { recursive: true });
mkdirSync(artifacts, { recursive: true });

let failures = 0;
function check(condition, what) {
  console.log(`${condition ? "ok  " : "FAIL"} ${what}`);
  if (!condition) failures += 1;
}

/// Starts a langsvr command and resolves with the process and the URL it prints.
function startServer(argv, pattern, timeoutMs = 120000) {
  return new Promise((resolve, reject) => {
    const child = spawn(langsvr, argv, { stdio: ["ignore", "pipe", "pipe"] });
    children.push(child);  // killed at the end whatever happens
    const lines = [];
    let resolved = false;
    setTimeout(() => { if (!resolved) { resolved = true; reject(new Error(`langsvr ${argv[0]} printed no address within ${timeoutMs} ms:\n${lines.join("\n")}`)); } }, timeoutMs);
    const onLine = (line) => {
      lines.push(line);
      const m = line.match(pattern);
      if (m && !resolved) { resolved = true; resolve({ child, url: m[1], lines }); }
    };
    createInterface({ input: child.stdout }).on("line", onLine);
    createInterface({ input: child.stderr }).on("line", onLine);
    child.on("exit", (code) => { if (!resolved) reject(new Error(`langsvr ${argv[0]} exited with ${code} before serving:\n${lines.join("\n")}`)); });
  });
}

async function waitFor(fn, what, timeoutMs) {
  const start = Date.now();
  for (;;) {
    const v = await fn();
    if (v) return v;
    if (Date.now() - start > timeoutMs) throw new Error(`timed out after ${timeoutMs} ms waiting for ${what}`);
    await new Promise((r) => setTimeout(r, 200));
  }
}

const frames = (page) => page.evaluate(() => Number(document.getElementById("frame").dataset.frames || 0));
const frameBytes = (page) => page.evaluate(async () => {
  const blob = await (await fetch(document.getElementById("frame").src)).blob();
  const bytes = new Uint8Array(await blob.arrayBuffer());
  let hash = 0;
  for (const b of bytes) hash = (hash * 31 + b) >>> 0;
  return `${bytes.length}:${hash}`;
});

const children = [];
const browser = await chromium.launch({ executablePath: chromiumPath, args: ["--no-sandbox", "--disable-gpu"] });
try {
  // 1. Training, watched live.
  const room = join(work, "room");
  const training = await startServer(
    ["train", "--data", "synth", "--synth-views", "16", "--synth-width", "64", "--synth-height", "64", "--iterations", "600",
      "--log-every", "20", "--snapshot-every", "100", "--out", room, "--serve", "--port", "0"],
    /serving the training pictures at (http:\/\/\S+)/);
  const page = await browser.newPage({ viewport: { width: 1100, height: 700 } });
  await page.goto(training.url);
  await waitFor(() => page.evaluate(() => !document.getElementById("training").hidden), "the training panel", 120000);
  await waitFor(() => page.evaluate(() => /iteration \d+/.test(document.getElementById("training-text").textContent)), "a progress line", 120000);
  await page.screenshot({ path: join(artifacts, "training_live.png") });
  const svg = await (await page.request.get(training.url + "training.svg")).text();
  check(svg.startsWith("<svg") && svg.includes("<polyline"), "the live training plot is an SVG with curves");
  await waitFor(() => page.evaluate(() => document.getElementById("training-text").textContent.startsWith("done")), "the end of training", 600000);
  await waitFor(async () => (await frames(page)) >= 1, "the trained scene's first frame", 60000);
  check(existsSync(join(room, "training.svg")) && existsSync(join(room, "training_log.csv")), "training wrote training.svg and training_log.csv");
  check(existsSync(join(room, "snapshots", "iter_000600.png")), "training wrote the final snapshot");
  const snapshot = await page.request.get(training.url + "snapshots/iter_000000.png");
  check(snapshot.ok() && (await snapshot.body()).subarray(1, 4).toString() === "PNG", "the first snapshot is served as PNG");
  await page.screenshot({ path: join(artifacts, "training_done.png") });
  training.child.kill("SIGTERM");

  // 2. The viewer on the written scene.
  const scene = join(room, "scene.lsvr");
  const serving = await startServer(["serve", scene, "--port", "0"], /serving (http:\/\/\S+)/);
  const view = await browser.newPage({ viewport: { width: 1100, height: 700 } });
  await view.goto(serving.url);
  await waitFor(async () => (await frames(view)) >= 1, "the first frame", 60000);
  const info = await (await view.request.get(serving.url + "api/info")).json();
  check(info.scene === true && info.voxels > 0 && info.channels.includes("relevancy"), `info: ${info.voxels} voxels, channels ${info.channels}`);
  await view.screenshot({ path: join(artifacts, "viewer_initial.png") });
  const before = await frameBytes(view);

  // Rotate: drag across the image.
  const box = await view.locator("#frame").boundingBox();
  let n = await frames(view);
  await view.mouse.move(box.x + box.width / 2, box.y + box.height / 2);
  await view.mouse.down();
  await view.mouse.move(box.x + box.width / 2 + 120, box.y + box.height / 2 + 20, { steps: 6 });
  await view.mouse.up();
  await waitFor(async () => (await frames(view)) > n, "a frame after the drag", 60000);
  await waitFor(() => view.evaluate(() => !inFlight && !dirty), "the last frame of the drag", 60000);
  const rotated = await frameBytes(view);
  check(rotated !== before, "dragging rotates the view (the image changed)");
  await view.screenshot({ path: join(artifacts, "viewer_rotated.png") });

  // Every channel renders.
  for (const channel of ["depth", "normal", "confidence", "rgb"]) {
    n = await frames(view);
    await view.selectOption("#channel", channel);
    await waitFor(async () => (await frames(view)) > n, `a ${channel} frame`, 60000);
    await view.screenshot({ path: join(artifacts, `viewer_${channel}.png`) });
  }
  check((await view.locator("#error").textContent()) === "", "no channel reported an error");

  // A query: the reported box is the CLI's, and the relevancy view differs from RGB.
  const rgbBytes = await frameBytes(view);
  n = await frames(view);
  await view.fill("#query", "red ball");
  await view.click("#query-button");
  await waitFor(() => view.evaluate(() => document.getElementById("answer").dataset.ready === "1"), "the query answer", 60000);
  await waitFor(async () => (await frames(view)) > n, "the relevancy frame", 60000);
  await waitFor(() => view.evaluate(() => !inFlight && !dirty), "the last relevancy frame", 60000);
  const answerText = await view.locator("#answer").textContent();
  console.log(answerText);
  const pageBox = JSON.parse(await view.evaluate(() => document.getElementById("answer").dataset.box || "null"));
  check(pageBox !== null, "the page reports a box for \"red ball\"");
  check((await view.locator("#channel").inputValue()) === "relevancy", "the page switched to the relevancy view");
  check((await frameBytes(view)) !== rgbBytes, "the relevancy view differs from the RGB view");
  await view.screenshot({ path: join(artifacts, "viewer_query_red_ball.png") });
  const cli = execFileSync(langsvr, ["query", "--scene", scene, "--text", "red ball"], { encoding: "utf8" });
  const m = cli.match(/#0: .*box \(([-\d.]+), ([-\d.]+), ([-\d.]+)\)-\(([-\d.]+), ([-\d.]+), ([-\d.]+)\)/);
  check(m !== null, "langsvr query reports a best match");
  if (m && pageBox) {
    const cliBox = m.slice(1).map(Number);
    const pageValues = [...pageBox.min, ...pageBox.max];
    check(cliBox.every((v, i) => Math.abs(v - pageValues[i]) < 2e-3), `the page's box ${pageValues.map((v) => v.toFixed(3))} is langsvr query's ${cliBox}`);
  }
  const glb = await view.request.get(serving.url + "api/export?format=glb&text=red%20ball");
  check(glb.ok() && (await glb.body()).subarray(0, 4).toString() === "glTF", "the matched voxels download as binary glTF");
  writeFileSync(join(artifacts, "red_ball.glb"), await glb.body());
  const bad = await view.request.get(serving.url + "api/frame?eye=1,2&target=0,0,0&up=0,0,1");
  check(bad.status() === 400 && (await bad.json()).error.includes("eye"), "a malformed frame request is a 400 naming the parameter");
} catch (e) {
  console.log(`FAIL ${e.message}`);
  failures += 1;
} finally {
  for (const c of children) c.kill("SIGTERM");
  await browser.close();
}
console.log(failures ? `${failures} check(s) failed; screenshots in ${artifacts}` : `all checks passed; screenshots in ${artifacts}`);
process.exit(failures ? 1 : 0);
