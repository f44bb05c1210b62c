// A Foxglove client that stops reading for 10 s must not slow the operator: the operator's fps
// and motion-to-photon p50 while it is stalled (from the client's own --stats-out) against the
// seconds before and after, when the same client read everything (it still gets frames after).
//   node stalled_client_test.mjs ws://127.0.0.1:PORT STATS.jsonl
import { connect, phase, sleep, statsLines, subscribeAll, waitFor } from "./harness.mjs";

const [url, statsPath] = process.argv.slice(2);
const fail = (m) => { console.error("FAIL: " + m); process.exit(1); };
const conn = await connect(url);
const got = subscribeAll(conn);
await waitFor(() => statsLines(statsPath).length >= 2 && got.messages > 20, 30000, "frames and statistics");
const b0 = statsLines(statsPath).length;
await sleep(8000);
const b1 = statsLines(statsPath).length;
conn.ws._socket.pause();  // stop reading: the kernel buffers fill, the bridge's writes stall
const before = got.messages;
await sleep(10000);
const s1 = statsLines(statsPath).length;
const during = got.messages - before;
conn.ws._socket.resume();
await waitFor(() => got.messages > before + during + 10, 15000, "messages after resuming");
const a0 = statsLines(statsPath).length;
await sleep(8000);
const a1 = statsLines(statsPath).length;
// Reading before and after the stall bracket it: the machine's own noise moves all three.
const lines = statsLines(statsPath);
const pre = phase(lines, b0 + 1, b1), stall = phase(lines, b1 + 1, s1), post = phase(lines, a0 + 1, a1);
console.log(`reading: ${JSON.stringify(pre)}; stalled 10 s: ${JSON.stringify(stall)}; reading again: ` +
            `${JSON.stringify(post)}; ${during} messages arrived while stalled (from buffers)`);
const reading = [...lines.slice(b0 + 1, b1), ...lines.slice(a0 + 1, a1)], stalled = lines.slice(b1 + 1, s1);
const p99 = (j) => (j.motion_to_photon_ms ? j.motion_to_photon_ms.p99 : NaN);
const perSecond = (l) => l.map((j) => `${j.fps.toFixed(0)}/${p99(j).toFixed(0)}`).join(" ");
console.log(`per second, fps/m2p p99 ms: reading ${perSecond(reading)}; stalled ${perSecond(stalled)}`);
if (pre.lines < 5 || stall.lines < 7 || post.lines < 5) fail("too few statistics lines");
const fps = Math.min(pre.fps, post.fps), m2p = Math.max(pre.m2p_p50_ms, post.m2p_p50_ms);
// The medians' bounds are loose: on the shared 2-core machine phases differ by 2x on their own (per
// second, 9-30 fps within one phase); a bridge that slowed the client throughout still falls out.
if (!(stall.fps >= 0.5 * fps)) fail(`fps fell from ${fps} to ${stall.fps} while a client stalled`);
if (!(stall.m2p_p50_ms <= 2 * m2p + 20))
  fail(`motion-to-photon p50 rose from ${m2p} to ${stall.m2p_p50_ms} ms while a client stalled`);
// A hold the medians would hide (a second or so of the 10): a second with next to no frames, or
// frames that waited a second (noise kept every second above a quarter of the slowest reading one).
const slowest = Math.min(...stalled.map((j) => j.fps)), floor = 0.25 * Math.min(...reading.map((j) => j.fps));
if (!(slowest >= floor && slowest > 0)) fail(`a second with ${slowest} fps while a client stalled (floor ${floor})`);
const worst = Math.max(...stalled.map(p99)), ceiling = Math.max(1000, 3 * Math.max(...reading.map(p99)));
if (!(worst <= ceiling)) fail(`motion-to-photon p99 ${worst} ms in a second while a client stalled (ceiling ${ceiling} ms)`);
conn.client.close();
process.exit(0);
