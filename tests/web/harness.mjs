// Shared by the Node tests of the Foxglove bridge: a real Foxglove client (@foxglove/ws-protocol's
// FoxgloveClient over the `ws` package), and the operator's statistics file read by line ranges.
import wsProtocol from "@foxglove/ws-protocol";
import fs from "node:fs";
import WebSocket from "ws";

const { FoxgloveClient } = wsProtocol;

export const decoder = new TextDecoder();

/// Connects; resolves with { client, ws, channels } once the server advertised its channels.
export function connect(url, timeoutMs = 10000) {
  return new Promise((resolve, reject) => {
    const ws = new WebSocket(url, [FoxgloveClient.SUPPORTED_SUBPROTOCOL]);
    const client = new FoxgloveClient({ ws });
    const timer = setTimeout(() => reject(new Error(`no advertise from ${url} in ${timeoutMs} ms`)), timeoutMs);
    client.on("error", (e) => reject(e));
    client.on("advertise", (channels) => {
      clearTimeout(timer);
      resolve({ client, ws, channels, info: client.serverInfo });
    });
  });
}

/// Subscribes to every channel; counts messages and payload bytes; `onMessage(topic, json)`.
export function subscribeAll(conn, onMessage) {
  const byId = new Map();
  const stats = { messages: 0, bytes: 0, byTopic: {} };
  for (const ch of conn.channels) byId.set(conn.client.subscribe(ch.id), ch);
  conn.client.on("message", ({ subscriptionId, data }) => {
    const ch = byId.get(subscriptionId);
    if (!ch) return;
    stats.messages += 1;
    stats.bytes += data.byteLength + 13;
    stats.byTopic[ch.topic] = (stats.byTopic[ch.topic] || 0) + 1;
    if (onMessage) onMessage(ch.topic, JSON.parse(decoder.decode(data)));
  });
  return stats;
}

/// Points of a foxglove.PointCloud message (JSON, data base64).
export function cloudPoints(m) {
  return Buffer.from(m.data, "base64").length / m.point_stride;
}

export const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

/// The operator's --stats-out lines (interval lines only).
export function statsLines(path) {
  if (!fs.existsSync(path)) return [];
  return fs.readFileSync(path, "utf8").split("\n").filter((l) => l.trim()).map((l) => JSON.parse(l))
    .filter((j) => !j.summary);
}

export async function waitFor(pred, timeoutMs, what) {
  const t0 = Date.now();
  while (!pred()) {
    if (Date.now() - t0 > timeoutMs) throw new Error(`timed out after ${timeoutMs} ms waiting for ${what}`);
    await sleep(50);
  }
}

export const median = (a) => {
  const s = a.filter((x) => x !== null && Number.isFinite(x)).sort((x, y) => x - y);
  return s.length ? s[Math.floor(s.length / 2)] : NaN;
};

/// fps and motion-to-photon p50 of the stats lines [from, to).
export function phase(lines, from, to) {
  const l = lines.slice(from, to);
  return { lines: l.length, fps: median(l.map((j) => j.fps)),
           m2p_p50_ms: median(l.map((j) => j.motion_to_photon_ms && j.motion_to_photon_ms.p50)) };
}
