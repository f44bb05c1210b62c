// The bridge's cost on the operator, in one run: phases of 0, 1 and 4 Foxglove subscribers (each
// subscribed to every channel and reading everything), then 0 again (what the machine's drift and
// noise alone move between phases), the operator's fps and motion-to-photon p50 per phase from its
// --stats-out, and what the subscribers received (messages/s, MB/s).
//   node bridge_cost.mjs ws://127.0.0.1:PORT STATS.jsonl SECONDS_PER_PHASE
import { connect, phase, sleep, statsLines, subscribeAll, waitFor } from "./harness.mjs";

const [url, statsPath, secs = "12"] = process.argv.slice(2);
const T = Number(secs) * 1000;
await waitFor(() => statsLines(statsPath).length >= 3, 30000, "the operator's statistics");
const results = [];
const conns = [];
for (const n of [0, 1, 4, 0]) {
  while (conns.length > n) conns.pop().client.close();
  while (conns.length < n) {
    const c = await connect(url);
    c.got = subscribeAll(c);
    conns.push(c);
  }
  await sleep(2000);  // settle
  const from = statsLines(statsPath).length;
  const m0 = conns.reduce((a, c) => a + c.got.messages, 0), b0 = conns.reduce((a, c) => a + c.got.bytes, 0);
  const t0 = Date.now();
  await sleep(T);
  const dt = (Date.now() - t0) / 1000;
  const to = statsLines(statsPath).length;
  const m1 = conns.reduce((a, c) => a + c.got.messages, 0), b1 = conns.reduce((a, c) => a + c.got.bytes, 0);
  const clouds = conns.reduce((a, c) => a + (c.got.byTopic["/fovea/cloud"] || 0), 0);
  const p = phase(statsLines(statsPath), from + 1, to);
  results.push({ subscribers: n, ...p, bridge_messages_per_s: (m1 - m0) / dt, bridge_MBps: (b1 - b0) / dt / 1e6,
                 clouds_per_subscriber: n ? clouds / n : 0 });
  console.log(JSON.stringify(results[results.length - 1]));
}
for (const c of conns) c.client.close();
console.log("| subscribers | operator fps | m2p p50 (ms) | bridge messages/s | bridge MB/s |");
console.log("| --- | --- | --- | --- | --- |");
for (const [i, r] of results.entries())
  console.log(`| ${r.subscribers}${i === 3 ? " again" : ""} | ${r.fps.toFixed(1)} | ${r.m2p_p50_ms.toFixed(1)} | ${r.bridge_messages_per_s.toFixed(0)} | ${r.bridge_MBps.toFixed(1)} |`);
process.exit(0);
