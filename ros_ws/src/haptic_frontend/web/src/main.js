// The simulator view: three.js scene (base frame, z up) of the scene, tool, proxy and
// contacts; force plot and gauge; controls mapped onto the bridge's services; hand dragging
// published on sim/hand_target. Everything comes from frontend_bridge (no other host).
import * as THREE from 'three';
import { OrbitControls } from 'three/examples/jsm/controls/OrbitControls.js';
import uPlot from 'uplot';
import { Connection } from './connection.js';
import { StreamSync } from './stream_sync.js';

const BACKGROUND = 0x20242b;
const PLOT_SECONDS = 5;
const MAX_GAUGE_N = 25;          // control_node's default max_force
const KEY_STEP_M = 0.0005;
const $ = (id) => document.getElementById(id);

// -- state the tests read (window.hapticView) ---------------------------------------------
const view = {
  connected: false, sceneVersion: 0, sceneMeshes: 0, toolPosition: null, poses: 0,
  displayHz: 0, latencyMs: null, lastState: null, messages: [], target: null,
  toothChunks: 0, toothTriangles: 0, toothUpdates: 0, resyncs: { scene: 0, tooth: 0 },
};
window.hapticView = view;
// for tests and screenshots: a base-frame point -> CSS pixel of the viewport; a scene
// object's bounding box (by a part of its entity id, e.g. 'molar')
view.project = (x, y, z) => {
  const v = new THREE.Vector3(x, y, z).project(camera);
  const rect = renderer.domElement.getBoundingClientRect();
  return [rect.left + ((v.x + 1) / 2) * rect.width, rect.top + ((1 - v.y) / 2) * rect.height];
};
// a fresh frame as a PNG data URL (rendered and read in one task: no preserved buffer)
// for tests: hide the tooth chunks to see what is behind them
view.showTooth = (on) => { toothGroup.visible = on; };
view.snapshot = () => { renderer.render(scene, camera); return renderer.domElement.toDataURL('image/png'); };
view.box = (name) => {
  const meshes = [...sceneGroup.children, ...toothGroup.children].filter((m) => m.name.includes(name));
  if (!meshes.length) return null;
  const b = new THREE.Box3();
  for (const m of meshes) b.expandByObject(m);
  return { min: b.min.toArray(), max: b.max.toArray() };
};

// -- three.js --------------------------------------------------------------------------------
const container = $('viewport');
// no MSAA: browsers without a GPU (software WebGL) pay for every sample
const renderer = new THREE.WebGLRenderer({ antialias: false });
renderer.setClearColor(BACKGROUND);
container.appendChild(renderer.domElement);
// WebGL in software (SwiftShader, llvmpipe: no GPU, e.g. a headless browser on the machine of
// the 1 kHz loop) draws on the CPU the loop shares: on 2 cores a frame of the tooth took
// 1-37 ms (half resolution), the first 1.6 s, and the page took 0.4 cores drawing at up to
// 30 frames/s. There the view draws at half resolution; everywhere it spends at most
// RENDER_SHARE of the time drawing (the frame's measured cost sets the gap to the next) and
// draws at most view.maxFps frames/s (30; '?fps=N' in the page's URL sets it).
const glContext = renderer.getContext();
const glInfo = glContext.getExtension('WEBGL_debug_renderer_info');
view.glRenderer = String(glContext.getParameter(glInfo ? glInfo.UNMASKED_RENDERER_WEBGL
  : glContext.RENDERER));
view.softwareRendering = /swiftshader|llvmpipe|softpipe|software/i.test(view.glRenderer);
renderer.setPixelRatio(window.devicePixelRatio * (view.softwareRendering ? 0.5 : 1));
const requestedFps = Number(new URLSearchParams(location.search).get('fps'));
view.maxFps = requestedFps > 0 ? Math.min(requestedFps, 60) : 30;
const RENDER_SHARE = 0.2;
view.renderMs = null;
if (view.softwareRendering) {
  say(`WebGL in software (${view.glRenderer}): half resolution, at most ${RENDER_SHARE * 100} %`
    + ' of the time drawing', 'warn');
}
const scene = new THREE.Scene();
const camera = new THREE.PerspectiveCamera(40, 1, 0.0005, 5);
camera.up.set(0, 0, 1);  // ROS base frame: z up (REP 103)
camera.position.set(0.06, -0.09, 0.26);
const orbit = new OrbitControls(camera, renderer.domElement);
orbit.target.set(0, 0, 0.2);
orbit.update();
scene.add(new THREE.HemisphereLight(0xffffff, 0x404040, 1.6));
const sun = new THREE.DirectionalLight(0xffffff, 1.8);
sun.position.set(0.3, -0.2, 0.8);
scene.add(sun);
const axes = new THREE.AxesHelper(0.01);
scene.add(axes);

const sceneGroup = new THREE.Group();
scene.add(sceneGroup);
const toolGroup = new THREE.Group();
scene.add(toolGroup);
const contactGroup = new THREE.Group();
scene.add(contactGroup);

function color(c) { return new THREE.Color(c.r, c.g, c.b); }
function material(c) {
  return new THREE.MeshStandardMaterial({
    color: color(c), transparent: c.a < 0.999, opacity: c.a, roughness: 0.6, metalness: 0.1,
    depthWrite: c.a >= 0.999,
  });
}
function setPose(object, pose) {
  const p = pose.position, q = pose.orientation;
  object.position.set(p.x, p.y, p.z);
  object.quaternion.set(q.x, q.y, q.z, q.w);
}

function primitiveMeshes(entity) {
  const out = [];
  for (const c of entity.cubes) {
    const m = new THREE.Mesh(new THREE.BoxGeometry(c.size.x, c.size.y, c.size.z), material(c.color));
    setPose(m, c.pose); out.push(m);
  }
  for (const s of entity.spheres) {
    const m = new THREE.Mesh(new THREE.SphereGeometry(0.5, 32, 16), material(s.color));
    m.scale.set(s.size.x, s.size.y, s.size.z); setPose(m, s.pose); out.push(m);
  }
  for (const t of entity.triangles) {
    const g = new THREE.BufferGeometry();
    const pos = new Float32Array(t.points.length * 3);
    t.points.forEach((p, i) => { pos[3 * i] = p.x; pos[3 * i + 1] = p.y; pos[3 * i + 2] = p.z; });
    g.setAttribute('position', new THREE.BufferAttribute(pos, 3));
    const perVertex = t.colors && t.colors.length === t.points.length;
    if (perVertex) {  // e.g. the tooth chunks: a colour per tissue
      const rgb = new Float32Array(t.colors.length * 3);
      t.colors.forEach((c, i) => { rgb[3 * i] = c.r; rgb[3 * i + 1] = c.g; rgb[3 * i + 2] = c.b; });
      g.setAttribute('color', new THREE.BufferAttribute(rgb, 3));
    }
    if (t.indices.length) g.setIndex(t.indices);
    g.computeVertexNormals();
    const mat = perVertex ? material({ r: 1, g: 1, b: 1, a: 1 }) : material(t.color);
    if (perVertex) mat.vertexColors = true;
    const m = new THREE.Mesh(g, mat);
    setPose(m, t.pose); out.push(m);
  }
  return out;
}

function clearGroup(group) {
  for (const child of [...group.children]) {
    group.remove(child);
    child.traverse((o) => { if (o.geometry) o.geometry.dispose(); if (o.material) o.material.dispose(); });
  }
}

function onScene(update) {
  if (update.deletions.length) clearGroup(sceneGroup);
  let version = view.sceneVersion;
  for (const entity of update.entities) {
    for (const m of primitiveMeshes(entity)) { m.name = entity.id; sceneGroup.add(m); }
    const meta = entity.metadata.find((kv) => kv.key === 'scene_version');
    if (meta) version = Number(meta.value);
  }
  view.sceneVersion = version;
  view.sceneMeshes = sceneGroup.children.length;
  sceneSync.received(version, true);  // each /scene message is the whole scene
}

// the carved tooth: one entity per display chunk, replaced in place (/tooth_mesh)
const TOOTH_SYNC_ID = 'tooth/_sync';
const toothGroup = new THREE.Group();
scene.add(toothGroup);
const toothChunks = new Map();  // entity id -> { meshes, triangles }
function dropChunk(id) {
  const old = toothChunks.get(id);
  if (!old) return;
  for (const m of old.meshes) { toothGroup.remove(m); m.geometry.dispose(); m.material.dispose(); }
  toothChunks.delete(id);
}
function onToothMesh(update) {
  for (const d of update.deletions) {
    if (d.type === 1) { for (const id of [...toothChunks.keys()]) dropChunk(id); }  // ALL
    else dropChunk(d.id);
  }
  for (const entity of update.entities) {
    if (entity.id === TOOTH_SYNC_ID) {  // not a chunk: numbers the updates (stream_sync.js)
      const meta = Object.fromEntries(entity.metadata.map((kv) => [kv.key, kv.value]));
      toothSync.received(Number(meta.sequence), meta.full === 'true');
      continue;
    }
    dropChunk(entity.id);
    const meshes = primitiveMeshes(entity);
    for (const m of meshes) { m.name = entity.id; toothGroup.add(m); }
    const triangles = entity.triangles.reduce((n, t) => n + (t.indices.length || t.points.length) / 3, 0);
    toothChunks.set(entity.id, { meshes, triangles });
  }
  view.toothUpdates++;
  view.toothChunks = toothChunks.size;
  view.toothTriangles = [...toothChunks.values()].reduce((n, c) => n + c.triangles, 0);
}

// tool: burr, shaft (foxglove cylinders are along z, three's along y), proxy
const burr = new THREE.Mesh(new THREE.SphereGeometry(0.5, 24, 12), material({ r: 0.85, g: 0.75, b: 0.3, a: 1 }));
const shaftGeometry = new THREE.CylinderGeometry(0.5, 0.5, 1, 20);
shaftGeometry.rotateX(Math.PI / 2);
const shaft = new THREE.Mesh(shaftGeometry, material({ r: 0.7, g: 0.72, b: 0.75, a: 1 }));
const proxy = new THREE.Mesh(new THREE.SphereGeometry(0.5, 24, 12), material({ r: 0.2, g: 0.8, b: 0.2, a: 0.45 }));
const ghost = new THREE.Mesh(new THREE.SphereGeometry(0.5, 12, 8),
  new THREE.MeshBasicMaterial({ color: 0x66aaff, wireframe: true }));
ghost.scale.setScalar(0.003);
for (const m of [burr, shaft, proxy, ghost]) { m.visible = false; toolGroup.add(m); }

function onTool(update) {
  for (const e of update.entities) {
    if (e.id === 'tool/burr' && e.spheres.length) {
      const s = e.spheres[0];
      setPose(burr, s.pose); burr.scale.set(s.size.x, s.size.y, s.size.z); burr.visible = true;
      view.toolPosition = [s.pose.position.x, s.pose.position.y, s.pose.position.z];
    } else if (e.id === 'tool/shaft' && e.cylinders.length) {
      const c = e.cylinders[0];
      setPose(shaft, c.pose); shaft.scale.set(c.size.x, c.size.y, c.size.z); shaft.visible = true;
    } else if (e.id === 'tool/proxy' && e.spheres.length) {
      const s = e.spheres[0];
      setPose(proxy, s.pose); proxy.scale.set(s.size.x, s.size.y, s.size.z); proxy.visible = true;
    }
  }
}

const arrows = [];
function onContacts(update) {
  const entity = update.entities.find((e) => e.id === 'contacts');
  if (!entity) return;
  const x = new THREE.Vector3(1, 0, 0);
  entity.arrows.forEach((a, i) => {
    if (!arrows[i]) { arrows[i] = new THREE.ArrowHelper(x, new THREE.Vector3(), 0.01, 0xff4433); contactGroup.add(arrows[i]); }
    const q = new THREE.Quaternion(a.pose.orientation.x, a.pose.orientation.y, a.pose.orientation.z, a.pose.orientation.w);
    const length = a.shaftLength + a.headLength;
    arrows[i].position.set(a.pose.position.x, a.pose.position.y, a.pose.position.z);
    arrows[i].setDirection(x.clone().applyQuaternion(q));
    arrows[i].setLength(length, Math.min(a.headLength, 0.8 * length), a.headDiameter);
    arrows[i].visible = true;
  });
  for (let i = entity.arrows.length; i < arrows.length; i++) arrows[i].visible = false;
}

function resize() {
  const w = container.clientWidth, h = container.clientHeight;
  renderer.setSize(w, h);
  camera.aspect = w / Math.max(h, 1);
  camera.updateProjectionMatrix();
}
window.addEventListener('resize', resize);
resize();

// -- force plot and gauge ------------------------------------------------------------------
const series = { '/servo_cf': [], '/measured_cf': [], '/sim/interaction_wrench': [] };
const plot = new uPlot({
  width: 310, height: 170, legend: { show: true },
  scales: { x: { time: false } },
  axes: [{ stroke: '#a9b2bd', grid: { stroke: '#2c323b' } },
    { stroke: '#a9b2bd', grid: { stroke: '#2c323b' }, label: '|F| [N]' }],
  series: [{ label: 't [s]' },
    { label: 'reference', stroke: '#f0c24b', width: 1.5 },
    { label: 'device (with weight support)', stroke: '#58a6ff', width: 1.5 },
    { label: 'felt', stroke: '#ff6b5e', width: 1.5 }],
}, [[], [], [], []], $('plot'));

function onWrench(topic) {
  return (msg, nowMs) => {
    const f = msg.wrench.force;
    const magnitude = Math.hypot(f.x, f.y, f.z);
    series[topic].push([nowMs / 1000, magnitude]);
    if (topic === '/servo_cf') referenceN = magnitude;
  };
}

// The page's text and the gauge change with the plot (10 a second), and only when their
// content does: every change of the page is a repaint and a composite of the whole page, which
// without a GPU (SwiftShader) is CPU taken from the 1 kHz loop.
let referenceN = null;
function setText(el, text) { if (el.textContent !== text) el.textContent = text; }
function setStyle(el, key, value) { if (el.style[key] !== value) el.style[key] = value; }
function refreshStatus() {
  setText($('rate'), conn.connected ? String(view.displayHz) : '–');
  const lat = view.latencyMs;
  setText($('latency'), lat === null ? '–' : Math.abs(lat) > 60000 ? 'sim time' : `${lat.toFixed(0)} ms`);
  if (referenceN === null) return;
  const bar = $('gauge-bar');
  setStyle(bar, 'width', `${Math.min(100, (100 * referenceN) / MAX_GAUGE_N).toFixed(0)}%`);
  setStyle(bar, 'background', referenceN > 0.8 * MAX_GAUGE_N ? '#e5533d'
    : referenceN > 0.4 * MAX_GAUGE_N ? '#f0c24b' : '#4caf50');
  setText($('gauge-text'), `${referenceN.toFixed(1)} N reference`);
}

function redrawPlot() {
  const now = Date.now() / 1000;
  const reference = series['/servo_cf'];
  for (const s of Object.values(series)) while (s.length && s[0][0] < now - PLOT_SECONDS) s.shift();
  const xs = reference.map((p) => p[0] - now);
  const at = (s) => reference.map((p) => { const hit = s.find((q) => q[0] >= p[0]); return hit ? hit[1] : null; });
  plot.setData([xs, reference.map((p) => p[1]), at(series['/measured_cf']), at(series['/sim/interaction_wrench'])]);
}
setInterval(redrawPlot, 100);

// -- the connection ----------------------------------------------------------------------
const TOPICS = ['/scene', '/tool', '/contacts', '/tooth_mesh', '/measured_cp', '/servo_cf', '/measured_cf',
  '/sim/interaction_wrench', '/frontend/state'];
const config = await fetch('config.json').then((r) => r.json()).catch(() => ({ ws_port: 8765 }));
const conn = new Connection(`ws://${location.hostname}:${config.ws_port}`, TOPICS, [
  { topic: 'sim/hand_target', schemaName: 'geometry_msgs/msg/PoseStamped' },
  { topic: 'sim/hand_grip', schemaName: 'std_msgs/msg/Float64' },
]);
window.hapticConnection = conn;
setInterval(refreshStatus, 100);  // with the plot (above)
// a lost /scene or /tooth_mesh message (a slow page: the bridge's queue dropped it) is asked for
// again; both restart with every new connection
const sceneSync = new StreamSync({ resubscribe: () => conn.resubscribe('/scene') });
const toothSync = new StreamSync({ resubscribe: () => conn.resubscribe('/tooth_mesh') });
conn.onStatus((text, level) => {
  const el = $('conn');
  view.connected = conn.connected;
  if (text === 'connected') { sceneSync.reset(); toothSync.reset(); }
  if (text === 'connected' || text.startsWith('disconnected') || text.startsWith('no bridge')) {
    el.textContent = text; el.className = level;
  } else { say(text, level); }
});
conn.on('/scene', onScene);
conn.on('/tool', onTool);
conn.on('/contacts', onContacts);
conn.on('/tooth_mesh', onToothMesh);
for (const topic of Object.keys(series)) conn.on(topic, onWrench(topic));

let poseTimes = [];
conn.on('/measured_cp', (msg, nowMs) => {
  view.poses++;
  poseTimes.push(nowMs);
  const stamp = msg.timestamp.seconds * 1000 + msg.timestamp.nanos / 1e6;
  view.latencyMs = nowMs - stamp;
  if (!dragging && !view.target) orbitToTool(msg.pose.position);
});

let aimed = false;
function orbitToTool(p) {
  if (aimed) return;
  aimed = true;
  orbit.target.set(p.x, p.y, p.z - 0.004);
  camera.position.set(p.x + 0.035, p.y - 0.05, p.z + 0.03);
  orbit.update();
}

conn.on('/frontend/state', (s) => {
  view.lastState = s;
  sceneSync.state(s.scene.version);
  toothSync.state(s.tooth_mesh.sequence);
  view.resyncs = { scene: sceneSync.resyncs, tooth: toothSync.resyncs };
  if (document.activeElement !== $('scene') && s.scene.name) ensureOption($('scene'), s.scene.name);
  if (document.activeElement !== $('strategy') && s.strategy) $('strategy').value = s.strategy;
  $('drill').hidden = !s.drill.available;
  if (s.drill.available && document.activeElement !== $('drill-on')) $('drill-on').checked = !!s.drill.enabled;
  const rec = $('record');
  setText(rec, s.recording ? 'stop recording' : 'record');
  rec.classList.toggle('active', !!s.recording);
  const safety = $('safety');
  setText(safety, `${s.safety.level}${s.safety.watchdog_state ? ` (watchdog ${s.safety.watchdog_state})` : ''}`);
  const safetyClass = s.safety.level === 'ok' ? 'good' : s.safety.level === 'warn' ? 'warn' : 'bad';
  if (safety.className !== safetyClass) safety.className = safetyClass;
  const r = s.rates, l = s.latency;
  const fmt = (v, d = 0) => (v === null || v === undefined ? '–' : Number(v).toFixed(d));
  setText($('info'), [
    `scene ${s.scene.name ?? '?'} v${s.scene.version}   strategy ${s.strategy ?? '?'}`,
    `driver ${fmt(r.driver_hz, 1)} Hz  control ${fmt(r.control_hz, 1)} Hz  virtual_env ${fmt(r.virtual_env_hz)} /s`,
    `driver→control ${fmt(l.command_median_ms, 2)} ms median, ${fmt(l.command_p99_ms, 2)} ms p99`,
    `hand grip ${fmt(s.hand.grip, 2)}  clients ${s.clients}`,
    ...s.safety.messages,
  ].join('\n'));
});

function ensureOption(select, value) {
  if (![...select.options].some((o) => o.value === value)) select.add(new Option(value, value));
  select.value = value;
}

function say(text, level = 'good') {
  const el = $('message');
  el.textContent = text; el.className = level;
  view.messages.push(text);
}

async function call(name, request) {
  try {
    const answer = await conn.call(name, request);
    say(answer.message, 'good');
    return answer;
  } catch (err) {
    say(`${name}: ${err.message}`, 'bad');
    return null;
  }
}

$('scene').addEventListener('change', (e) => { call('select_scene', { scene: e.target.value }); e.target.blur(); });
$('strategy').addEventListener('change', (e) => { call('set_strategy', { strategy: e.target.value }); e.target.blur(); });
$('reset-proxy').addEventListener('click', () => call('reset', { target: 'proxy' }));
$('reset-tool').addEventListener('click', () => { view.target = null; ghost.visible = false; call('reset', { target: 'tool' }); });
$('record').addEventListener('click', () => {
  const active = view.lastState && view.lastState.recording;
  call('recording', active ? { action: 'stop' } : { action: 'start', format: $('rec-format').value });
});
$('drill-on').addEventListener('change', (e) => call('drill', { enabled: e.target.checked }));
$('drill-speed').addEventListener('change', (e) => call('drill', { burr_speed_rpm: Number(e.target.value) }));

// -- hand dragging: sim/hand_target -----------------------------------------------------------
const dragToggle = $('drag');
let dragging = null;
let grip = 1.0;
const raycaster = new THREE.Raycaster();
const pointer = new THREE.Vector2();

function currentTarget() {
  if (view.target) return view.target.clone();
  if (view.toolPosition) return new THREE.Vector3(...view.toolPosition);
  return null;
}

function sendTarget(p) {
  view.target = p.clone();
  ghost.position.copy(p); ghost.visible = true; dirty = true;
  conn.publish('sim/hand_target', {
    header: { frame_id: config.frame_id || 'base' },
    pose: { position: { x: p.x, y: p.y, z: p.z } },
  });
}

function planeHit(event, plane) {
  const rect = renderer.domElement.getBoundingClientRect();
  pointer.set(((event.clientX - rect.left) / rect.width) * 2 - 1, -((event.clientY - rect.top) / rect.height) * 2 + 1);
  raycaster.setFromCamera(pointer, camera);
  return raycaster.ray.intersectPlane(plane, new THREE.Vector3());
}

dragToggle.addEventListener('change', () => {
  orbit.enabled = !dragToggle.checked;
  $('mode').textContent = dragToggle.checked ? 'dragging the hand' : '';
});
renderer.domElement.addEventListener('pointerdown', (event) => {
  if (!dragToggle.checked) return;
  const start = currentTarget();
  if (!start) return;
  // horizontal plane through the target; with shift a vertical plane facing the camera
  const normal = event.shiftKey
    ? new THREE.Vector3().subVectors(camera.position, start).setZ(0).normalize()
    : new THREE.Vector3(0, 0, 1);
  const plane = new THREE.Plane().setFromNormalAndCoplanarPoint(normal, start);
  const hit = planeHit(event, plane);
  if (!hit) return;
  dragging = { plane, hit, start, vertical: event.shiftKey };
  renderer.domElement.setPointerCapture(event.pointerId);
});
renderer.domElement.addEventListener('pointermove', (event) => {
  if (!dragging) return;
  const hit = planeHit(event, dragging.plane);
  if (!hit) return;
  const delta = hit.sub(dragging.hit);
  const p = dragging.start.clone();
  if (dragging.vertical) p.z += delta.z; else { p.x += delta.x; p.y += delta.y; }
  sendTarget(p);
});
renderer.domElement.addEventListener('pointerup', () => { dragging = null; });
window.addEventListener('keydown', (event) => {
  const t = event.target;
  if (t.tagName === 'SELECT' || (t.tagName === 'INPUT' && t.type !== 'checkbox')) return;
  const step = { ArrowLeft: [-1, 0, 0], ArrowRight: [1, 0, 0], ArrowUp: [0, 1, 0], ArrowDown: [0, -1, 0],
    PageUp: [0, 0, 1], PageDown: [0, 0, -1] }[event.key];
  if (step) {
    const p = currentTarget();
    if (!p) return;
    p.add(new THREE.Vector3(...step).multiplyScalar(KEY_STEP_M * (event.shiftKey ? 4 : 1)));
    sendTarget(p);
    event.preventDefault();
  } else if (event.key === 'g' || event.key === 'G') {
    grip = grip > 0.5 ? 0.0 : 1.0;
    conn.publish('sim/hand_grip', { data: grip });
    say(grip ? 'hand grips the tool' : 'hand released the tool');
  }
});

// -- render loop and rates --------------------------------------------------------------------
// render only when something changed (software WebGL on a busy machine is the page's main
// cost), paced by the last frame's cost (RENDER_SHARE, above)
let dirty = true;
let lastRender = 0;
let renderGapMs = 0;  // from the last frame's cost (above)
for (const topic of ['/scene', '/tool', '/contacts', '/tooth_mesh']) conn.on(topic, () => { dirty = true; });
orbit.addEventListener('change', () => { dirty = true; });
window.addEventListener('resize', () => { dirty = true; });

function frame() {
  const now = Date.now();
  poseTimes = poseTimes.filter((t) => t > now - 1000);
  view.displayHz = poseTimes.length;
  view.connected = conn.connected;
  if (dirty && now - lastRender >= renderGapMs) {
    const begin = performance.now();
    renderer.render(scene, camera);
    glContext.finish();  // the frame's whole cost, the GPU process's (in software: CPU) too
    view.renderMs = performance.now() - begin;
    renderGapMs = Math.max(1000 / view.maxFps, view.renderMs / RENDER_SHARE);
    dirty = false;
    lastRender = now;
    view.frames = (view.frames || 0) + 1;
  }
  requestAnimationFrame(frame);
}
requestAnimationFrame(frame);
