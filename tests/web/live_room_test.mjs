// The live fused room through the bridge and the web view: remote_server fuses the synthetic living
// room as it streams it (started once this client watches), so the clouds a Foxglove client receives
// must arrive from the first fused frames on and grow as the room is fused; meanwhile chromium opens
// --web and its screenshot of the live room must not be blank.
//   node live_room_test.mjs ws://127.0.0.1:PORT http://127.0.0.1:WEB_PORT/ OUT_DIR
import fs from "node:fs";
import path from "node:path";
import { pagePixels, pageState, viewDrawn, withPage } from "./browser.mjs";
import { cloudPoints, connect, median, sleep, subscribeAll, waitFor } from "./harness.mjs";

const [url, webUrl, outDir] = process.argv.slice(2);
const fail = (m) => { console.error("FAIL: " + m); process.exit(1); };
const t0 = Date.now();
const conn = await connect(url, 20000);
const clouds = [];  // { t (s since connecting), frame, points }
subscribeAll(conn, (topic, m) => {
  if (topic === "/fovea/cloud") clouds.push({ t: (Date.now() - t0) / 1000, frame: m.frame, points: cloudPoints(m) });
});
await waitFor(() => clouds.some((c) => c.points > 0), 20000, "a cloud with points");
const first = clouds.find((c) => c.points > 0).t;

// The browser on the room while it is being fused.
await sleep(4000);
let shot;
await withPage(webUrl, async (page, logs) => {
  let s = await pageState(page);
  for (const t1 = Date.now(); !(s.frames >= 10 && s.points > 1000) && Date.now() - t1 < 15000; s = await pageState(page))
    await sleep(200);
  if (!(s.frames >= 10 && s.points > 1000)) fail(`page: ${JSON.stringify(s)}\n${logs.join("\n")}`);
  await sleep(1000);
  fs.mkdirSync(outDir, { recursive: true });
  shot = path.join(outDir, "web_view_live_room.png");
  await page.screenshot({ path: shot });
  const pix = await pagePixels(page);
  console.log("pixels:", JSON.stringify(pix.view));
  if (!viewDrawn(pix.view)) fail(`the live room looks blank (${shot}): ${JSON.stringify(pix.view)}`);
  if (s.errors.length) fail("status from the bridge: " + s.errors.join("; "));
});
await waitFor(() => clouds.length && clouds[clouds.length - 1].t >= first + 12, 20000, "12 s of clouds");
conn.client.close();

// Growth: the first ten clouds with points against those of the last 3 s (medians: a frame whose
// regions were superseded on the way may be smaller). The server starts once this client has
// subscribed (web_e2e_test.sh), so the first clouds are of the first fused frames, when few surfels
// are stable yet (only stable ones are streamed) and the camera has seen little of the room.
const last = clouds[clouds.length - 1].t;
const early = clouds.filter((c) => c.points > 0).slice(0, 10).map((c) => c.points);
const late = clouds.filter((c) => c.t >= last - 3).map((c) => c.points);
const frames = clouds.map((c) => c.frame);
console.log(`${clouds.length} clouds in ${last.toFixed(1)} s (frames ${frames[0]}..${frames[frames.length - 1]}); ` +
            `first points at ${first.toFixed(1)} s; median points: first ten ${median(early)} (${early.join(" ")}), last 3 s ${median(late)}; ` +
            `screenshot ${shot}`);
if (clouds.length < 40) fail(`only ${clouds.length} clouds`);
if (frames.some((f, i) => i && f <= frames[i - 1])) fail("cloud frame ids do not increase");
if (!(median(late) >= 1.5 * median(early))) fail(`the clouds did not grow with the map: ${median(early)} -> ${median(late)} points`);
process.exit(0);
