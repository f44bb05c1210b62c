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
if (pre.lines < 5 || stall.lines < 7 || post.lines < 5) fail("too few statistics lines");
const fps = Math.min(pre.fps, post.fps), m2p = Math.max(pre.m2p_p50_ms, post.m2p_p50_ms);
// Loose bounds: on the shared 2-core machine phases differ by 2x on their own; a bridge that held
// up the client would stop it (fps near 0, motion-to-photon in seconds).
if (!(stall.fps >= 0.5 * fps)) fail(`fps fell from ${fps} to ${stall.fps} while a client stalled`);
if (!(stall.m2p_p50_ms <= 2 * m2p + 20))
  fail(`motion-to-photon p50 rose from ${m2p} to ${stall.m2p_p50_ms} ms while a client stalled`);
conn.client.close();
process.exit(0);
