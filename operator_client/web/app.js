// Fovea's live web view: a Foxglove WebSocket client (foxglove.websocket.v1, JSON channels of the
// operator_client's bridge) that draws the assembled cloud with three.js, the gaze point and the
// region rings, and plots the client's per-second statistics over the last minute.
import * as THREE from "./three.module.js";

const REGION_COLORS = [[1.0, 0.25, 0.2], [1.0, 0.65, 0.1], [0.95, 0.95, 0.2], [0.3, 0.9, 0.35],
                       [0.25, 0.65, 1.0], [0.7, 0.4, 1.0], [0.8, 0.8, 0.8], [0.5, 0.5, 0.5]];  // = the viewer's
const WINDOW_S = 60;

// What a test (or a curious user) can read: window.fovea.
const state = window.fovea = { connected: false, frames: 0, lastFrameId: null, points: 0, statsLines: 0,
                               colorBy: "rgb", plots: { fps: [], m2p50: [], m2p99: [], mbps: [], complete: [] },
                               errors: [] };
const hud = document.getElementById("hud"), statusEl = document.getElementById("status");

// --- three.js scene -------------------------------------------------------------------------
let dirty = true;  // draw only when something changed: software GL has no cycles to spare
const container = document.getElementById("view");
const renderer = new THREE.WebGLRenderer({ antialias: false, preserveDrawingBuffer: true });
renderer.setPixelRatio(1);
container.appendChild(renderer.domElement);
const scene = new THREE.Scene();
scene.background = new THREE.Color(0x111111);
const camera = new THREE.PerspectiveCamera(60, 1, 0.01, 200);
const geometry = new THREE.BufferGeometry();
// Square splats sized by their region's voxel (like the desktop viewer: edge = 1.4 × voxel, at
// least 5 mm for the unsampled fovea), perspective-correct, clamped to 2..24 px.
const material = new THREE.ShaderMaterial({
  uniforms: { focalPx: { value: 600 } },
  vertexShader: `
    attribute float splat; attribute vec3 color; uniform float focalPx; varying vec3 vColor;
    void main() {
      vec4 mv = modelViewMatrix * vec4(position, 1.0);
      gl_Position = projectionMatrix * mv;
      gl_PointSize = clamp(splat * focalPx / max(-mv.z, 1e-3), 2.0, 24.0);
      vColor = color;
    }`,
  fragmentShader: `varying vec3 vColor; void main() { gl_FragColor = vec4(vColor, 1.0); }`,
});
const cloud = new THREE.Points(geometry, material);
cloud.frustumCulled = false;
scene.add(cloud);
const gazeDot = new THREE.Mesh(new THREE.SphereGeometry(1, 16, 12), new THREE.MeshBasicMaterial({ color: 0xff4033 }));
gazeDot.visible = false;
scene.add(gazeDot);
const rings = new THREE.Group();
scene.add(rings);
let positions = new Float32Array(0), rgb = new Float32Array(0), regionRgb = new Float32Array(0), splats = new Float32Array(0);

function resize() {
  const w = container.clientWidth, h = container.clientHeight;
  renderer.setSize(w, h, false);
  renderer.domElement.style.width = w + "px";
  renderer.domElement.style.height = h + "px";
  camera.aspect = w / Math.max(1, h);
  camera.updateProjectionMatrix();
  material.uniforms.focalPx.value = h / (2 * Math.tan((camera.fov * Math.PI) / 360));
  dirty = true;
}
window.addEventListener("resize", resize);
resize();

// Orbit around the target: drag to turn, wheel to zoom (no add-ons needed).
const view = { eye: new THREE.Vector3(0, 0, 0), target: new THREE.Vector3(0, 0, 1), up: new THREE.Vector3(0, -1, 0) };
let home = null;
function applyView() {
  dirty = true;
  camera.position.copy(view.eye);
  camera.up.copy(view.up);
  camera.lookAt(view.target);
}
function setHome(h) {
  home = h;
  view.eye.fromArray(h.eye_m); view.target.fromArray(h.target_m); view.up.fromArray(h.up);
  // Looking from the eye at the target, step back a little so the operator's own view is in front.
  const back = view.eye.clone().sub(view.target).normalize().multiplyScalar(0.5);
  view.eye.add(back);
  applyView();
}
let drag = null;
renderer.domElement.addEventListener("pointerdown", (e) => { drag = { x: e.clientX, y: e.clientY }; });
window.addEventListener("pointerup", () => { drag = null; });
window.addEventListener("pointermove", (e) => {
  if (!drag) return;
  const dx = (e.clientX - drag.x) * 0.005, dy = (e.clientY - drag.y) * 0.005;
  drag = { x: e.clientX, y: e.clientY };
  const off = view.eye.clone().sub(view.target);
  off.applyAxisAngle(view.up.clone().normalize(), -dx);
  const side = off.clone().cross(view.up).normalize();
  off.applyAxisAngle(side, dy);
  view.eye.copy(view.target).add(off);
  applyView();
});
renderer.domElement.addEventListener("wheel", (e) => {
  e.preventDefault();
  const off = view.eye.clone().sub(view.target).multiplyScalar(Math.exp(e.deltaY * 0.001));
  view.eye.copy(view.target).add(off);
  applyView();
}, { passive: false });
document.getElementById("reset").onclick = () => home && setHome(home);
function toggleMode() {
  state.colorBy = state.colorBy === "rgb" ? "region" : "rgb";
  document.getElementById("mode").textContent = state.colorBy === "rgb" ? "colour: RGB (R)" : "colour: region (R)";
  applyColors();
}
document.getElementById("mode").onclick = toggleMode;
window.addEventListener("keydown", (e) => { if (e.key === "r" || e.key === "R") toggleMode(); });

function applyColors() {
  const c = state.colorBy === "rgb" ? rgb : regionRgb;
  if (c.length) geometry.setAttribute("color", new THREE.BufferAttribute(c, 3));
  dirty = true;
}

// --- Foxglove messages ----------------------------------------------------------------------
function base64Bytes(s) {
  if (Uint8Array.fromBase64) return Uint8Array.fromBase64(s);
  const bin = atob(s), out = new Uint8Array(bin.length);
  for (let i = 0; i < bin.length; ++i) out[i] = bin.charCodeAt(i);
  return out;
}

function onCloud(m) {
  const bytes = base64Bytes(m.data), stride = m.point_stride, n = Math.floor(bytes.length / stride);
  const off = {};
  for (const f of m.fields) off[f.name] = f.offset;
  const dv = new DataView(bytes.buffer, bytes.byteOffset, bytes.byteLength);
  if (positions.length !== n * 3) {
    positions = new Float32Array(n * 3); rgb = new Float32Array(n * 3); regionRgb = new Float32Array(n * 3);
    splats = new Float32Array(n);
  }
  const voxel = m.voxel_size_m || [];
  for (let i = 0, o = 0; i < n; ++i, o += stride) {
    positions[3 * i] = dv.getFloat32(o + off.x, true);
    positions[3 * i + 1] = dv.getFloat32(o + off.y, true);
    positions[3 * i + 2] = dv.getFloat32(o + off.z, true);
    rgb[3 * i] = bytes[o + off.red] / 255; rgb[3 * i + 1] = bytes[o + off.green] / 255; rgb[3 * i + 2] = bytes[o + off.blue] / 255;
    const region = bytes[o + off.region], rc = REGION_COLORS[Math.min(region, 7)];
    splats[i] = 1.4 * Math.max(voxel[region] || 0, 0.005);
    regionRgb[3 * i] = rc[0]; regionRgb[3 * i + 1] = rc[1]; regionRgb[3 * i + 2] = rc[2];
  }
  geometry.setAttribute("position", new THREE.BufferAttribute(positions, 3));
  geometry.setAttribute("splat", new THREE.BufferAttribute(splats, 1));
  applyColors();
  geometry.setDrawRange(0, n);
  state.frames += 1;
  state.points = n;
  state.lastFrameId = m.frame;
}

function onScene(m) {
  dirty = true;
  rings.clear();
  gazeDot.visible = false;
  for (const e of m.entities) {
    for (const s of e.spheres || []) {
      gazeDot.position.set(s.pose.position.x, s.pose.position.y, s.pose.position.z);
      gazeDot.scale.setScalar(s.size.x);
      gazeDot.visible = true;
      state.gaze = [s.pose.position.x, s.pose.position.y, s.pose.position.z];
    }
    for (const l of e.lines || []) {
      const g = new THREE.BufferGeometry().setFromPoints(l.points.map((p) => new THREE.Vector3(p.x, p.y, p.z)));
      const mat = new THREE.LineBasicMaterial({ color: new THREE.Color(l.color.r, l.color.g, l.color.b) });
      rings.add(l.type === 1 ? new THREE.LineLoop(g, mat) : new THREE.Line(g, mat));
    }
  }
}

const latest = {};
function onStats(s) {
  if (s.summary) return;
  state.statsLines += 1;
  const t = s.t_s, p = state.plots;
  const push = (k, v) => { p[k].push([t, v]); while (p[k].length && p[k][0][0] < t - WINDOW_S) p[k].shift(); };
  push("fps", s.fps);
  push("m2p50", s.motion_to_photon_ms ? s.motion_to_photon_ms.p50 : null);
  push("m2p99", s.motion_to_photon_ms ? s.motion_to_photon_ms.p99 : null);
  push("mbps", s.bandwidth_MBps);
  push("complete", s.frames > 0 && s.complete_frames !== undefined ? (100 * s.complete_frames) / s.frames : null);
  Object.assign(latest, s);
  drawPlots(t);
}

function drawPlot(id, series, colors, t, fixedMax) {
  const c = document.getElementById(id), g = c.getContext("2d"), W = c.width, H = c.height;
  g.clearRect(0, 0, W, H);
  let max = fixedMax || 0;
  if (!fixedMax) for (const s of series) for (const [, v] of s) if (v !== null && v > max) max = v;
  max = max > 0 ? max * 1.15 : 1;
  g.strokeStyle = "#262626"; g.fillStyle = "#777"; g.font = "10px sans-serif";
  for (let i = 1; i < 4; ++i) { g.beginPath(); g.moveTo(0, (H * i) / 4); g.lineTo(W, (H * i) / 4); g.stroke(); }
  g.fillText(max.toFixed(max < 10 ? 2 : 0), 2, 10);
  g.fillText("-60 s", 2, H - 3);
  series.forEach((s, k) => {
    g.strokeStyle = colors[k]; g.lineWidth = 1.5; g.beginPath();
    let started = false;
    for (const [ts, v] of s) {
      if (v === null || v === undefined) { started = false; continue; }
      const x = W - ((t - ts) / WINDOW_S) * W, y = H - (v / max) * H;
      if (started) g.lineTo(x, y); else { g.moveTo(x, y); started = true; }
    }
    g.stroke();
  });
}
function drawPlots(t) {
  const p = state.plots, last = (a) => (a.length && a[a.length - 1][1] !== null ? a[a.length - 1][1] : NaN);
  drawPlot("p-fps", [p.fps], ["#4fc3f7"], t);
  drawPlot("p-m2p", [p.m2p50, p.m2p99], ["#81c784", "#ffb74d"], t);
  drawPlot("p-mbps", [p.mbps], ["#ba68c8"], t);
  drawPlot("p-complete", [p.complete], ["#e57373"], t, 100);
  document.getElementById("v-fps").textContent = last(p.fps).toFixed(1);
  document.getElementById("v-m2p").textContent = `${last(p.m2p50).toFixed(1)} / ${last(p.m2p99).toFixed(1)}`;
  document.getElementById("v-mbps").textContent = last(p.mbps).toFixed(2);
  document.getElementById("v-complete").textContent = last(p.complete).toFixed(0);
}

// --- connection -----------------------------------------------------------------------------
async function connect() {
  const cfg = await (await fetch("fovea.json", { cache: "no-store" })).json();
  if (!home) setHome(cfg);
  const ws = new WebSocket(`ws://${location.hostname}:${cfg.foxglove_port}`, [cfg.subprotocol]);
  ws.binaryType = "arraybuffer";
  const handlers = {};  // subscription id -> handler
  const decoder = new TextDecoder();
  ws.onopen = () => { state.connected = true; };
  ws.onclose = () => { state.connected = false; hud.textContent = "disconnected; retrying…"; setTimeout(connect, 1000); };
  ws.onmessage = (ev) => {
    if (typeof ev.data === "string") {
      const m = JSON.parse(ev.data);
      if (m.op === "advertise") {
        const wanted = { "/fovea/cloud": onCloud, "/fovea/gaze": onScene, "/fovea/stats": onStats };
        const subs = [];
        for (const ch of m.channels) if (wanted[ch.topic]) { handlers[ch.id] = wanted[ch.topic]; subs.push({ id: ch.id, channelId: ch.id }); }
        ws.send(JSON.stringify({ op: "subscribe", subscriptions: subs }));
      } else if (m.op === "status") {
        state.errors.push(m.message);
        statusEl.textContent = m.message;
      }
      return;
    }
    const dv = new DataView(ev.data);
    if (dv.getUint8(0) !== 1) return;
    const handler = handlers[dv.getUint32(1, true)];
    if (handler) handler(JSON.parse(decoder.decode(new Uint8Array(ev.data, 13))));
  };
}
connect().catch((e) => { state.errors.push(String(e)); hud.textContent = "cannot reach the operator client: " + e; });

function frame() {
  if (dirty) renderer.render(scene, camera);
  dirty = false;
  if (state.frames) {
    hud.textContent = `${latest.profile || ""}  frame ${state.lastFrameId} (${state.frames} shown)  ${state.points} points` +
                      `\n${(latest.fps || 0).toFixed(1)} fps  m2p p50 ${latest.motion_to_photon_ms ? (latest.motion_to_photon_ms.p50 || 0).toFixed(1) : "–"} ms` +
                      `  ${(latest.bandwidth_MBps || 0).toFixed(2)} MB/s  colour: ${state.colorBy}`;
  }
  requestAnimationFrame(frame);
}
requestAnimationFrame(frame);
