// Shared by the browser tests of the web view: Debian's chromium, headless, driven by puppeteer-core
// (software WebGL, no network of its own), the page's window.fovea state, and pixel statistics of
// the WebGL canvas and the plots.
import fs from "node:fs";
import os from "node:os";
import path from "node:path";
import puppeteer from "puppeteer-core";

/// Runs `body(page, logs)` on `url` in a fresh headless chromium; closes it whatever happens.
export async function withPage(url, body) {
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
    return await body(page, logs);
  } finally {
    await browser.close();
    fs.rmSync(profile, { recursive: true, force: true });
  }
}

/// The page's state (window.fovea), copied out.
export const pageState = (page) => page.evaluate(() => JSON.parse(JSON.stringify({
  frames: window.fovea.frames, id: window.fovea.lastFrameId, points: window.fovea.points,
  stats: window.fovea.statsLines, fps: window.fovea.plots.fps.length, m2p: window.fovea.plots.m2p50.length,
  errors: window.fovea.errors, gaze: window.fovea.gaze || null })));

/// Pixel statistics of the 3D view and of the four plots: lit = share of pixels away from the
/// background, std = luminance deviation, colours = distinct 12-bit colours, traced = pixels close to
/// a plot's series colour (the colours of app.js).
export const pagePixels = (page) => page.evaluate(() => {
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

/// The 3D view is not blank: enough pixels off the background, with contrast and many colours.
export const viewDrawn = (view) => view.lit > 0.05 && view.std > 5 && view.colours > 50;
