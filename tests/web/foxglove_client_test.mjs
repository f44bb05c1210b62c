// A real Foxglove client against operator_client --foxglove: the advertised channels and their
// schemas (checked against Foxglove's published JSON Schemas), ≥ 20 clouds with their frame ids
// and point counts (written to OUT for the comparison with the client's own frame dumps), a joint
// state and a statistics message.
//   node foxglove_client_test.mjs ws://127.0.0.1:PORT OUT.json
import jsonschema from "@foxglove/schemas/jsonschema.js";
import fs from "node:fs";
import { cloudPoints, connect, subscribeAll, waitFor } from "./harness.mjs";

const [url, out] = process.argv.slice(2);
const fail = (m) => { console.error("FAIL: " + m); process.exit(1); };
const want = { "/fovea/cloud": "foxglove.PointCloud", "/fovea/gaze": "foxglove.SceneUpdate",
               "/tf": "foxglove.FrameTransforms", "/robot/joint_state": "fovea.JointState",
               "/fovea/stats": "fovea.Statistics" };

// Every property we declare exists in Foxglove's schema with the same type (recursively).
function subsetOf(ours, theirs, path) {
  if (!theirs) fail(`${path}: not in Foxglove's schema`);
  if (ours.type && theirs.type && ours.type !== theirs.type) fail(`${path}: type ${ours.type}, Foxglove says ${theirs.type}`);
  if (ours.contentEncoding && ours.contentEncoding !== theirs.contentEncoding) fail(`${path}: contentEncoding`);
  for (const [k, v] of Object.entries(ours.properties || {})) subsetOf(v, (theirs.properties || {})[k], `${path}.${k}`);
  if (ours.items) subsetOf(ours.items, theirs.items, `${path}[]`);
}

const conn = await connect(url);
const topics = Object.fromEntries(conn.channels.map((c) => [c.topic, c]));
for (const [topic, schemaName] of Object.entries(want)) {
  const c = topics[topic];
  if (!c) fail(`channel ${topic} not advertised (got ${Object.keys(topics)})`);
  if (c.schemaName !== schemaName) fail(`${topic}: schema ${c.schemaName}, want ${schemaName}`);
  if (c.encoding !== "json") fail(`${topic}: encoding ${c.encoding}`);
  const schema = JSON.parse(c.schema);
  if (schemaName.startsWith("foxglove.")) subsetOf(schema, jsonschema[schemaName.slice(9)], schemaName);
}
console.log(`advertised: ${conn.channels.map((c) => `${c.topic} (${c.schemaName})`).join(", ")}`);

const clouds = [], joints = [], stats = [];
let scenes = 0, transforms = 0;
subscribeAll(conn, (topic, m) => {
  if (topic === "/fovea/cloud") clouds.push({ frame: m.frame, points: cloudPoints(m), frame_id: m.frame_id });
  else if (topic === "/robot/joint_state") joints.push(m);
  else if (topic === "/fovea/stats") stats.push(m);
  else if (topic === "/fovea/gaze") scenes += 1;
  else if (topic === "/tf") transforms += 1;
});
await waitFor(() => clouds.length >= 25 && joints.length >= 1 && stats.length >= 1, 40000,
              "25 clouds, a joint state and a statistics line");
conn.client.close();
if (clouds.some((c) => c.frame_id !== "map")) fail("cloud not in the map frame");
if (joints[0].position.length !== 7 || joints[0].name[0] !== "panda_joint1") fail("joint state: " + JSON.stringify(joints[0]));
if (!(stats[0].fps >= 0) || !stats[0].motion_to_photon_ms) fail("statistics: " + JSON.stringify(stats[0]));
if (!scenes || !transforms) fail(`no gaze scene (${scenes}) or transforms (${transforms})`);
fs.writeFileSync(out, JSON.stringify({ clouds, joints: joints.length, stats: stats.length, scenes, transforms }));
console.log(`received ${clouds.length} clouds (${clouds[0].points}..${clouds[clouds.length - 1].points} points), ` +
            `${joints.length} joint states, ${stats.length} statistics lines, ${scenes} scenes, ${transforms} transforms`);
process.exit(0);
