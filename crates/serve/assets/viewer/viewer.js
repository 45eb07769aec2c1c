// The completion viewer: sends a scan file to the REST API as it is, draws the answer's
// observed and predicted points (coloured by `source`) with three.js, and shows the answer's
// quality block, timings and batch size. Everything it shows comes from the API's JSON answer;
// an error shows the API's own message.

import * as THREE from "three";
import { OrbitControls } from "/assets/three/OrbitControls.js";

/** Colours of the layers (also the legend swatches and what the browser test counts). */
export const COLOURS = {
  observed: [40, 120, 255],
  predicted: [255, 120, 0],
  reference: [0, 190, 80],
};

/** Media type of a scan file, by its extension (docs/api.md, "Completion bodies"). */
function mediaType(name) {
  const ext = name.toLowerCase().split(".").pop();
  return {
    ply: "application/x-ply",
    pcd: "application/x-pcd",
    xyz: "text/plain",
    txt: "text/plain",
    csv: "text/csv",
    json: "application/json",
    las: "application/vnd.las",
    laz: "application/vnd.laszip",
    e57: "application/vnd.e57",
  }[ext] ?? "application/octet-stream";
}

const $ = (id) => document.getElementById(id);

function authHeaders() {
  const key = $("api-key").value.trim();
  return key ? { Authorization: `Bearer ${key}` } : {};
}

function setStatus(state, text) {
  const status = $("status");
  status.dataset.state = state;
  status.textContent = text;
}

/** Shows an API error: the HTTP status and the API's own message. */
function showError(status, message) {
  const error = $("error");
  error.hidden = false;
  error.dataset.status = String(status);
  error.dataset.message = message;
  error.textContent = status ? `HTTP ${status}: ${message}` : message;
  setStatus("error", "Failed.");
}

function clearError() {
  const error = $("error");
  error.hidden = true;
  error.textContent = "";
  delete error.dataset.status;
  delete error.dataset.message;
}

/** The message of an error answer: `{"error": {"message"}}` (REST) or `{"error": "…"}`. */
async function errorMessage(response) {
  const text = await response.text();
  try {
    const body = JSON.parse(text);
    if (typeof body.error === "string") return body.error;
    if (body.error && typeof body.error.message === "string") return body.error.message;
  } catch (_) {
    // Not JSON: the text itself.
  }
  return text || response.statusText;
}

// ---------------------------------------------------------------------------------------
// The 3D view.

const view = $("view");
let renderer;
try {
  renderer = new THREE.WebGLRenderer({ antialias: false, preserveDrawingBuffer: true });
} catch (e) {
  view.textContent = `WebGL is not available in this browser: ${e.message}`;
}
const scene = new THREE.Scene();
scene.background = new THREE.Color(0xffffff);
const camera = new THREE.PerspectiveCamera(45, 1, 0.001, 1000);
let controls;
const layers = { observed: null, predicted: null, reference: null };
let home = { target: new THREE.Vector3(), position: new THREE.Vector3(0, 0, 3) };

function render() {
  if (renderer) renderer.render(scene, camera);
}

function resize() {
  if (!renderer) return;
  const { clientWidth: w, clientHeight: h } = view;
  renderer.setSize(w, h, false);
  camera.aspect = w / Math.max(h, 1);
  camera.updateProjectionMatrix();
  render();
}

if (renderer) {
  renderer.setPixelRatio(1);
  view.appendChild(renderer.domElement);
  controls = new OrbitControls(camera, renderer.domElement);
  controls.addEventListener("change", render);
  window.addEventListener("resize", resize);
  resize();
}

/** An sRGB colour given as 0–255 components (drawn as given: three.js works in linear RGB). */
function rgb([r, g, b]) {
  return new THREE.Color().setRGB(r / 255, g / 255, b / 255, THREE.SRGBColorSpace);
}

/** A points layer of `points` ([[x, y, z]]) in one colour, or per-point `colours`. */
function pointsLayer(points, colour, colours) {
  const positions = new Float32Array(points.length * 3);
  points.forEach((p, i) => positions.set(p, 3 * i));
  const geometry = new THREE.BufferGeometry();
  geometry.setAttribute("position", new THREE.BufferAttribute(positions, 3));
  const material = new THREE.PointsMaterial({ size: 3, sizeAttenuation: false });
  if (colours) {
    geometry.setAttribute("color", new THREE.BufferAttribute(colours, 3));
    material.vertexColors = true;
  } else {
    material.color = rgb(colour);
  }
  return new THREE.Points(geometry, material);
}

function replaceLayer(name, layer) {
  if (layers[name]) {
    scene.remove(layers[name]);
    layers[name].geometry.dispose();
    layers[name].material.dispose();
  }
  layers[name] = layer;
  if (layer) {
    layer.visible = $(`show-${name}`).checked;
    scene.add(layer);
  }
}

/** Points the camera at the bounding sphere of every drawn layer and keeps that as home. */
function frame() {
  const box = new THREE.Box3();
  for (const layer of Object.values(layers)) if (layer) box.expandByObject(layer);
  if (box.isEmpty()) return;
  const sphere = box.getBoundingSphere(new THREE.Sphere());
  const distance = sphere.radius / Math.sin((camera.fov * Math.PI) / 360);
  camera.near = distance / 1000;
  camera.far = distance * 10;
  camera.updateProjectionMatrix();
  home = {
    target: sphere.center.clone(),
    position: sphere.center.clone().add(new THREE.Vector3(0.6, 0.45, 1).normalize().multiplyScalar(distance)),
  };
  resetView();
}

function resetView() {
  camera.position.copy(home.position);
  if (controls) {
    controls.target.copy(home.target);
    controls.update();
  }
  render();
}

// ---------------------------------------------------------------------------------------
// Reference clouds, read in the page (PLY ascii / binary little-endian, XYZ, CSV, raw f32).

const PLY_TYPES = {
  char: ["getInt8", 1], int8: ["getInt8", 1], uchar: ["getUint8", 1], uint8: ["getUint8", 1],
  short: ["getInt16", 2], int16: ["getInt16", 2], ushort: ["getUint16", 2], uint16: ["getUint16", 2],
  int: ["getInt32", 4], int32: ["getInt32", 4], uint: ["getUint32", 4], uint32: ["getUint32", 4],
  float: ["getFloat32", 4], float32: ["getFloat32", 4], double: ["getFloat64", 8], float64: ["getFloat64", 8],
};

function parsePly(buffer) {
  const bytes = new Uint8Array(buffer);
  // latin1: one character per byte, so string indices are byte offsets.
  const head = new TextDecoder("latin1").decode(bytes.subarray(0, Math.min(bytes.length, 65536)));
  const end = head.indexOf("end_header");
  if (!head.startsWith("ply") || end < 0) throw new Error("not a PLY file");
  const bodyStart = head.indexOf("\n", end) + 1;
  let format = "";
  let vertices = 0;
  const props = [];
  let inVertex = false;
  for (const line of head.slice(0, end).split(/\r?\n/)) {
    const w = line.trim().split(/\s+/);
    if (w[0] === "format") format = w[1];
    else if (w[0] === "element") {
      inVertex = w[1] === "vertex";
      if (inVertex) vertices = Number(w[2]);
      else if (vertices === 0) throw new Error("the reference PLY must list its vertices first");
    } else if (w[0] === "property" && inVertex) {
      if (w[1] === "list") throw new Error("list properties on vertices are not read");
      props.push([w[2], w[1]]);
    }
  }
  const index = ["x", "y", "z"].map((k) => props.findIndex(([name]) => name === k));
  if (index.some((i) => i < 0)) throw new Error("the reference PLY has no x, y, z");
  const points = [];
  if (format === "ascii") {
    const lines = new TextDecoder().decode(bytes.subarray(bodyStart)).split(/\r?\n/);
    for (let i = 0; i < vertices && i < lines.length; i++) {
      const v = lines[i].trim().split(/\s+/).map(Number);
      points.push(index.map((j) => v[j]));
    }
  } else if (format === "binary_little_endian") {
    const data = new DataView(buffer, bodyStart);
    const layout = props.map(([, type]) => {
      const t = PLY_TYPES[type];
      if (!t) throw new Error(`unknown PLY type ${type}`);
      return t;
    });
    const stride = layout.reduce((s, [, size]) => s + size, 0);
    const offsets = layout.map((_, i) => layout.slice(0, i).reduce((s, [, size]) => s + size, 0));
    const n = Math.min(vertices, Math.floor(data.byteLength / stride));
    for (let i = 0; i < n; i++) {
      points.push(index.map((j) => data[layout[j][0]](i * stride + offsets[j], true)));
    }
  } else {
    throw new Error(`PLY format ${format} is not read here`);
  }
  return points;
}

function parseText(text) {
  const points = [];
  for (const line of text.split(/\r?\n/)) {
    const v = line.trim().split(/[\s,;]+/).map(Number);
    if (v.length >= 3 && v.slice(0, 3).every(Number.isFinite)) points.push(v.slice(0, 3));
  }
  return points;
}

function parseRaw(buffer) {
  const f = new Float32Array(buffer, 0, Math.floor(buffer.byteLength / 12) * 3);
  const points = [];
  for (let i = 0; i < f.length; i += 3) points.push([f[i], f[i + 1], f[i + 2]]);
  return points;
}

async function readReference(file) {
  const type = mediaType(file.name);
  const buffer = await file.arrayBuffer();
  const points =
    type === "application/x-ply" ? parsePly(buffer)
      : type.startsWith("text/") ? parseText(new TextDecoder().decode(buffer))
        : parseRaw(buffer);
  if (points.length === 0) throw new Error("the reference holds no points");
  return points;
}

/** Distance from each of `points` to its nearest point of `reference` (a uniform grid). */
function nearestDistances(points, reference) {
  const box = new THREE.Box3().setFromPoints(reference.map((p) => new THREE.Vector3(...p)));
  const size = box.getSize(new THREE.Vector3());
  const cell = Math.max(size.x, size.y, size.z, 1e-9) / Math.cbrt(reference.length);
  const key = (x, y, z) => `${x},${y},${z}`;
  const grid = new Map();
  const cellOf = (p) => [0, 1, 2].map((a) => Math.floor((p[a] - box.min.getComponent(a)) / cell));
  for (const p of reference) {
    const k = key(...cellOf(p));
    if (!grid.has(k)) grid.set(k, []);
    grid.get(k).push(p);
  }
  return points.map((p) => {
    const [cx, cy, cz] = cellOf(p);
    let best = Infinity;
    for (let r = 0; ; r++) {
      for (let x = cx - r; x <= cx + r; x++)
        for (let y = cy - r; y <= cy + r; y++)
          for (let z = cz - r; z <= cz + r; z++) {
            if (Math.max(Math.abs(x - cx), Math.abs(y - cy), Math.abs(z - cz)) !== r) continue;
            for (const q of grid.get(key(x, y, z)) ?? []) {
              const d = Math.hypot(p[0] - q[0], p[1] - q[1], p[2] - q[2]);
              if (d < best) best = d;
            }
          }
      // Every point within r·cell of p has been seen.
      if (best <= r * cell) return best;
      if (r >= 4) break;
    }
    // Far from every cell searched: the exhaustive minimum.
    for (const q of reference) {
      const d = Math.hypot(p[0] - q[0], p[1] - q[1], p[2] - q[2]);
      if (d < best) best = d;
    }
    return best;
  });
}

// ---------------------------------------------------------------------------------------
// The answer.

let answer = null;
let reference = null;

function predictedColours(distances, scale) {
  const colours = new Float32Array(distances.length * 3);
  distances.forEach((d, i) => {
    const t = Math.min(d / scale, 1);
    colours.set([t, 0.75 * (1 - t), 0.2 * (1 - t)], 3 * i);
  });
  return colours;
}

/** What the answer's points are relative to (a georeferenced LAS scan), else 0. */
function origin() {
  return answer?.origin ?? [0, 0, 0];
}

/** The reference in the answer's frame. */
function referenceInFrame() {
  const o = origin();
  return reference.map((p) => [p[0] - o[0], p[1] - o[1], p[2] - o[2]]);
}

function drawReference() {
  replaceLayer("reference", reference ? pointsLayer(referenceInFrame(), COLOURS.reference) : null);
}

function drawAnswer() {
  const observed = [];
  const predicted = [];
  answer.points.forEach((p, i) => (answer.source[i] === 1 ? predicted : observed).push(p));
  replaceLayer("observed", pointsLayer(observed, COLOURS.observed));
  let colours = null;
  const legend = $("legend");
  legend.hidden = true;
  if (reference && $("by-distance").checked && predicted.length > 0) {
    const inFrame = referenceInFrame();
    const distances = nearestDistances(predicted, inFrame);
    const box = new THREE.Box3().setFromPoints(inFrame.map((p) => new THREE.Vector3(...p)));
    const scale = 0.05 * box.getBoundingSphere(new THREE.Sphere()).radius;
    colours = predictedColours(distances, scale);
    const mean = distances.reduce((s, d) => s + d, 0) / distances.length;
    legend.hidden = false;
    legend.textContent =
      `Predicted points coloured by distance to the reference: green 0, red ≥ ${scale.toPrecision(3)} ` +
      `(5 % of the reference's radius, in the scan's units); mean ${mean.toPrecision(3)}.`;
  }
  replaceLayer("predicted", pointsLayer(predicted, COLOURS.predicted, colours));
  render();
}

function formatValue(v) {
  if (typeof v === "number") return Number.isInteger(v) ? String(v) : v.toPrecision(4);
  if (v === null) return "—";
  return String(v);
}

/** Fills `table` with one row per scalar of `object`, nested objects as dotted keys. */
function fillTable(table, object, prefix) {
  table.replaceChildren();
  const rows = [];
  const walk = (o, path) => {
    for (const [k, v] of Object.entries(o)) {
      const key = path ? `${path}.${k}` : k;
      if (v !== null && typeof v === "object" && !Array.isArray(v)) walk(v, key);
      else rows.push([key, v]);
    }
  };
  walk(object, "");
  for (const [key, v] of rows) {
    const tr = table.insertRow();
    tr.insertCell().textContent = key;
    const cell = tr.insertCell();
    cell.textContent = formatValue(v);
    cell.dataset.key = prefix ? `${prefix}.${key}` : key;
    cell.dataset.value = JSON.stringify(v);
  }
}

function showAnswer() {
  $("answer").hidden = false;
  const predicted = answer.source.filter((s) => s === 1).length;
  fillTable($("summary"), {
    model: answer.model,
    version: answer.version,
    request_id: answer.request_id,
    points: answer.points.length,
    predicted,
    batch_size: answer.batch_size,
    sampling: answer.sampling,
  }, "");
  fillTable($("quality"), answer.quality, "quality");
  fillTable($("timing"), answer.timing_ms, "timing_ms");
  const expected = answer.quality.expected_gt_to_pre;
  $("quality").caption?.remove();
  if (expected) {
    const caption = $("quality").createCaption();
    caption.textContent =
      `Expected Gt→Pre ${expected.value.toPrecision(3)} (interval ${expected.low.toPrecision(3)}–${expected.high.toPrecision(3)})`;
  }
  const link = $("download");
  if (link.href) URL.revokeObjectURL(link.href);
  link.href = URL.createObjectURL(new Blob([plyOf(answer)], { type: "application/x-ply" }));
  link.hidden = false;
}

/** The completed cloud as an ASCII PLY with each vertex's `source` (0 observed, 1 predicted). */
function plyOf(a) {
  const lines = [
    "ply",
    "format ascii 1.0",
    `comment aranet model ${a.model} version ${a.version} request ${a.request_id}`,
    ...(a.origin ? [`comment origin ${JSON.stringify(a.origin)} (the vertices are relative to it)`] : []),
    `element vertex ${a.points.length}`,
    "property float x",
    "property float y",
    "property float z",
    "property uchar source",
    "end_header",
  ];
  a.points.forEach((p, i) => lines.push(`${p[0]} ${p[1]} ${p[2]} ${a.source[i]}`));
  return lines.join("\n") + "\n";
}

// ---------------------------------------------------------------------------------------
// Requests.

async function loadModels() {
  const select = $("model");
  try {
    const response = await fetch("/v1/models", { headers: authHeaders() });
    if (!response.ok) {
      showError(response.status, await errorMessage(response));
      return;
    }
    const list = await response.json();
    const previous = select.value;
    select.replaceChildren();
    const names = [...new Set(list.models.map((m) => m.name))];
    for (const name of names) {
      const option = new Option(name, name);
      option.selected = list.models.some((m) => m.name === name && m.default);
      select.add(option);
    }
    if (names.includes(previous)) select.value = previous;
    clearError();
    setStatus("idle", names.length ? "Pick a scan." : "The server serves no model.");
  } catch (e) {
    showError(0, `the server cannot be reached: ${e.message}`);
  }
}

let scanFile = null;

function pickScan(file) {
  scanFile = file;
  $("drop").textContent = file ? file.name : "or drop a scan here";
}

async function complete(event) {
  event.preventDefault();
  clearError();
  if (!scanFile) {
    showError(0, "pick a scan file first");
    return;
  }
  const model = $("model").value;
  if (!model) {
    showError(0, "no model to send the scan to");
    return;
  }
  setStatus("busy", `Completing ${scanFile.name} with ${model} …`);
  $("complete").disabled = true;
  try {
    const response = await fetch(`/v1/models/${encodeURIComponent(model)}/complete`, {
      method: "POST",
      headers: { "Content-Type": mediaType(scanFile.name), Accept: "application/json", ...authHeaders() },
      body: scanFile,
    });
    if (!response.ok) {
      showError(response.status, await errorMessage(response));
      return;
    }
    answer = await response.json();
    drawReference();
    drawAnswer();
    frame();
    showAnswer();
    setStatus("done", `Completed: ${answer.source.filter((s) => s === 1).length} points predicted.`);
  } catch (e) {
    showError(0, `the request failed: ${e.message}`);
  } finally {
    $("complete").disabled = false;
  }
}

async function pickReference(file) {
  clearError();
  if (!file) return;
  try {
    reference = await readReference(file);
  } catch (e) {
    reference = null;
    showError(0, `reference ${file.name}: ${e.message}`);
    return;
  }
  drawReference();
  $("show-reference").disabled = false;
  $("by-distance").disabled = false;
  if (answer) drawAnswer();
  frame();
}

// ---------------------------------------------------------------------------------------
// Wiring.

$("request").addEventListener("submit", complete);
$("scan-file").addEventListener("change", (e) => pickScan(e.target.files[0] ?? null));
$("reference-file").addEventListener("change", (e) => pickReference(e.target.files[0] ?? null));
$("api-key").addEventListener("change", loadModels);
const drop = $("drop");
drop.addEventListener("dragover", (e) => {
  e.preventDefault();
  drop.classList.add("over");
});
drop.addEventListener("dragleave", () => drop.classList.remove("over"));
drop.addEventListener("drop", (e) => {
  e.preventDefault();
  drop.classList.remove("over");
  pickScan(e.dataTransfer.files[0] ?? null);
});
for (const name of Object.keys(layers)) {
  $(`show-${name}`).addEventListener("change", (e) => {
    if (layers[name]) layers[name].visible = e.target.checked;
    render();
  });
}
$("by-distance").addEventListener("change", () => answer && drawAnswer());
$("reset-view").addEventListener("click", resetView);
for (const [name, colour] of Object.entries(COLOURS)) {
  for (const swatch of document.querySelectorAll(`.swatch.${name}`)) {
    swatch.style.background = `rgb(${colour.join(",")})`;
  }
}
loadModels();
