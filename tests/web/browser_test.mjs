// A real browser against operator_client --web: Debian's chromium, headless, driven by
// puppeteer-core. Waits for frames, checks that the frame counter advances, that the canvas is not
// blank (pixel statistics of the WebGL canvas) and that the plots have data; saves screenshots
// (colour by RGB, then by region).
//   node browser_test.mjs http://127.0.0.1:PORT/ OUT_DIR
import fs from "node:fs";
import os from "node:os";
import path from "node:path";
import puppeteer from "puppeteer-core";

const [url, outDir] = process.argv.slice(2);
const fail = (m) => { console.error("FAIL: " + m); process.exit(1); };
const profile = fs.mkdtempSync(path.join(os.tmpdir(), "fovea-chromium-"));
const browser = await puppeteer.launch({
  executablePath: process.env.CHROMIUM || "/usr/bin/chromium",
  headless: true,
  // The closed network: no QUIC, no component updates, no sync, no first-run; software WebGL.
  args: ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--use-gl=angle", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
         `--user-data-dir=${profile}`, "--window-size=1400,800"],
  userDataDir: profile,
  defaultViewport: { width: 1400, height: 800 },
});
try {
  const page = await browser.newPage();
  const logs = [];
  page.on("console", (m) => logs.push(`console.${m.type()}: ${m.text()}`));
  page.on("pageerror", (e) => logs.push(`page error: ${e.message}`));
  await page.goto(url, { waitUntil: "load", timeout: 20000 });
  const state = () => page.evaluate(() => JSON.parse(JSON.stringify({
    frames: window.fovea.frames, id: window.fovea.lastFrameId, points: window.fovea.points,
    stats: window.fovea.statsLines, fps: window.fovea.plots.fps.length, m2p: window.fovea.plots.m2p50.length,
    errors: window.fovea.errors, gaze: window.fovea.gaze || null })));
  const t0 = Date.now();
  let s = await state();
  while (!(s.frames >= 10 && s.stats >= 6)) {
    if (Date.now() - t0 > 30000) fail(`page got ${s.frames} frames, ${s.stats} stats lines in 30 s\n${logs.join("\n")}`);
    await new Promise((r) => setTimeout(r, 200));
    s = await state();
  }
  let s2 = await state();
  for (const t1 = Date.now(); !(s2.frames >= s.frames + 5 && s2.id !== s.id) && Date.now() - t1 < 10000;) {
    await new Promise((r) => setTimeout(r, 200));
    s2 = await state();
  }
  if (!(s2.frames >= s.frames + 5 && s2.id !== s.id)) fail(`frame counter did not advance: ${JSON.stringify([s, s2])}`);
  if (!(s2.points > 1000)) fail(`${s2.points} points in the last frame`);
  if (!s2.gaze) fail("no gaze point");
  // Pixel statistics of the WebGL canvas (drawn with preserveDrawingBuffer) and of the plots.
  const pix = await page.evaluate(() => {
    // lit: share of pixels away from the background; traced: pixels close to a plot's series colour.
    const measure = (src, bg, series = []) => {
      const c = document.createElement("canvas");
      c.width = src.width; c.height = src.height;
      const g = c.getContext("2d");
      g.drawImage(src, 0, 0);
      const d = g.getImageData(0, 0, c.width, c.height).data;
      let lit = 0, traced = 0, sum = 0, sum2 = 0;
      const colours = new Set();
      for (let i = 0; i < d.length; i += 4) {
        const y = 0.299 * d[i] + 0.587 * d[i + 1] + 0.114 * d[i + 2];
        sum += y; sum2 += y * y;
        if (Math.abs(d[i] - bg[0]) + Math.abs(d[i + 1] - bg[1]) + Math.abs(d[i + 2] - bg[2]) > 24) lit += 1;
        colours.add((d[i] >> 4) << 8 | (d[i + 1] >> 4) << 4 | d[i + 2] >> 4);
        if (series.some((c) => Math.abs(d[i] - c[0]) + Math.abs(d[i + 1] - c[1]) + Math.abs(d[i + 2] - c[2]) < 60)) traced += 1;
      }
      const n = d.length / 4, mean = sum / n;
      return { lit: lit / n, traced, std: Math.sqrt(Math.max(0, sum2 / n - mean * mean)), colours: colours.size };
    };
    const out = { view: measure(document.querySelector("#view canvas"), [17, 17, 17]) };
    const series = { "p-fps": [[0x4f, 0xc3, 0xf7]], "p-m2p": [[0x81, 0xc7, 0x84], [0xff, 0xb7, 0x4d]],
                     "p-mbps": [[0xba, 0x68, 0xc8]], "p-complete": [[0xe5, 0x73, 0x73]] };  // = app.js
    for (const [id, c] of Object.entries(series)) out[id] = measure(document.getElementById(id), [0, 0, 0], c);
    return out;
  });
  console.log("pixels:", JSON.stringify(pix));
  if (!(pix.view.lit > 0.05 && pix.view.std > 5 && pix.view.colours > 50)) fail("the 3D view looks blank: " + JSON.stringify(pix.view));
  for (const id of ["p-fps", "p-m2p", "p-mbps", "p-complete"])
    if (!(pix[id].traced >= 20)) fail(`plot ${id} has no data drawn: ${JSON.stringify(pix[id])}`);
  if (!(s2.fps >= 3 && s2.m2p >= 3)) fail(`plots have ${s2.fps} fps and ${s2.m2p} m2p points`);
  if (s2.errors.length) fail("status from the bridge: " + s2.errors.join("; "));
  fs.mkdirSync(outDir, { recursive: true });
  await page.screenshot({ path: path.join(outDir, "web_view.png") });
  await page.keyboard.press("r");
  await new Promise((r) => setTimeout(r, 500));
  await page.screenshot({ path: path.join(outDir, "web_view_regions.png") });
  console.log(`browser: ${s2.frames} frames shown (frame id ${s.id} -> ${s2.id}), ${s2.points} points, ` +
              `${s2.stats} statistics lines; screenshots in ${outDir}`);
} finally {
  await browser.close();
  fs.rmSync(profile, { recursive: true, force: true });
}
process.exit(0);
