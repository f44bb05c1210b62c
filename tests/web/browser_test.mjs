// A real browser against operator_client --web: Debian's chromium, headless, driven by
// puppeteer-core. Waits for frames, checks that the frame counter advances, that the canvas is not
// blank (pixel statistics of the WebGL canvas) and that the plots have data; saves screenshots
// (colour by RGB, then by region).
//   node browser_test.mjs http://127.0.0.1:PORT/ OUT_DIR
import fs from "node:fs";
import path from "node:path";
import { pagePixels, pageState, viewDrawn, withPage } from "./browser.mjs";

const [url, outDir] = process.argv.slice(2);
const fail = (m) => { console.error("FAIL: " + m); process.exit(1); };
await withPage(url, async (page, logs) => {
  const t0 = Date.now();
  let s = await pageState(page);
  while (!(s.frames >= 10 && s.stats >= 6)) {
    if (Date.now() - t0 > 30000) fail(`page got ${s.frames} frames, ${s.stats} stats lines in 30 s\n${logs.join("\n")}`);
    await new Promise((r) => setTimeout(r, 200));
    s = await pageState(page);
  }
  let s2 = await pageState(page);
  for (const t1 = Date.now(); !(s2.frames >= s.frames + 5 && s2.id !== s.id) && Date.now() - t1 < 10000;) {
    await new Promise((r) => setTimeout(r, 200));
    s2 = await pageState(page);
  }
  if (!(s2.frames >= s.frames + 5 && s2.id !== s.id)) fail(`frame counter did not advance: ${JSON.stringify([s, s2])}`);
  if (!(s2.points > 1000)) fail(`${s2.points} points in the last frame`);
  if (!s2.gaze) fail("no gaze point");
  const pix = await pagePixels(page);
  console.log("pixels:", JSON.stringify(pix));
  if (!viewDrawn(pix.view)) fail("the 3D view looks blank: " + JSON.stringify(pix.view));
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
});
process.exit(0);
