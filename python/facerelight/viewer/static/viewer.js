// The live view: sends the controls' state over the websocket, draws the
// JPEG frames that come back. Newest frame wins: a frame older than the one
// on screen is dropped.
"use strict";

const $ = (id) => document.getElementById(id);
const viewer = {
  state: null,
  selected: 0,
  maxLights: 8,
  seq: 0,
  shown: -1,
  dragging: false,
  // What was shown: the count, when (performance.now()), the latency of each
  // frame from its control change, the server's render times.
  stats: { frames: 0, drafts: 0, lastDraft: false, shownAt: [], latencies: [], renderMs: [], errors: 0, lastMs: null },
};
window.viewer = viewer;
let ws = null;
let meta = null;

function hex(c) {
  return "#" + c.map((v) => Math.round(v * 255).toString(16).padStart(2, "0")).join("");
}
function unhex(h) {
  return [1, 3, 5].map((i) => parseInt(h.slice(i, i + 2), 16) / 255);
}

// `moving`: a slider is being moved (its "input" events); its "change"
// event, at the end, sends the state again as a full frame.
function send(moving = false) {
  if (!ws || ws.readyState !== WebSocket.OPEN) return;
  viewer.seq += 1;
  viewer.state.draft = (viewer.dragging || moving) && $("draft").checked;
  ws.send(JSON.stringify({ type: "state", seq: viewer.seq, t: performance.now(), state: viewer.state }));
}
viewer.send = send;

function showError(text) {
  const e = $("error");
  if (text) {
    e.textContent = text;
    e.hidden = false;
  } else {
    e.hidden = true;
    e.textContent = "";
  }
}

// A position on a disc (x, y in [-1, 1], y up) as light angles: the front
// hemisphere of a sphere seen from the camera.
function anglesAt(x, y) {
  let r2 = x * x + y * y;
  if (r2 > 1) {
    const r = Math.sqrt(r2);
    x /= r;
    y /= r;
    r2 = 1;
  }
  const z = Math.sqrt(Math.max(0, 1 - r2));
  const deg = 180 / Math.PI;
  return [Math.atan2(x, z) * deg, Math.asin(Math.max(-1, Math.min(1, y))) * deg];
}
function discOf(light) {
  const rad = Math.PI / 180;
  const el = light.elevation * rad;
  const az = light.azimuth * rad;
  return [Math.cos(el) * Math.sin(az), Math.sin(el), Math.cos(el) * Math.cos(az)];
}

function setDirection(i, azimuth, elevation) {
  const light = viewer.state.lights[i];
  if (!light) return;
  light.azimuth = Math.round(azimuth * 100) / 100;
  light.elevation = Math.round(elevation * 100) / 100;
  drawGizmo();
  const out = document.querySelector(`#lights li[data-i="${i}"] .angles`);
  if (out) out.textContent = `${light.azimuth.toFixed(0)}°, ${light.elevation.toFixed(0)}°`;
  send();
}
viewer.setDirection = setDirection;

function dragOn(canvas, toAngles) {
  const move = (ev) => {
    const r = canvas.getBoundingClientRect();
    const x = ((ev.clientX - r.left) / r.width) * 2 - 1;
    const y = 1 - ((ev.clientY - r.top) / r.height) * 2;
    const [az, el] = toAngles(x, y);
    setDirection(viewer.selected, az, el);
  };
  canvas.addEventListener("pointerdown", (ev) => {
    if (!viewer.state.lights.length) return;
    viewer.dragging = true;
    canvas.setPointerCapture(ev.pointerId);
    move(ev);
  });
  canvas.addEventListener("pointermove", (ev) => viewer.dragging && move(ev));
  // The drag's end: its last position drawn again in full (no draft).
  const stop = () => {
    if (!viewer.dragging) return;
    viewer.dragging = false;
    send();
  };
  canvas.addEventListener("pointerup", stop);
  canvas.addEventListener("pointercancel", stop);
}

function drawGizmo() {
  const c = $("gizmo");
  const g = c.getContext("2d");
  const r = c.width / 2;
  g.clearRect(0, 0, c.width, c.height);
  g.strokeStyle = "#555";
  g.beginPath();
  g.arc(r, r, r - 2, 0, 2 * Math.PI);
  g.stroke();
  viewer.state.lights.forEach((light, i) => {
    const [x, y, z] = discOf(light);
    g.beginPath();
    g.arc(r + x * (r - 8), r - y * (r - 8), i === viewer.selected ? 7 : 5, 0, 2 * Math.PI);
    g.fillStyle = hex(light.color);
    g.strokeStyle = "#fff";
    if (z >= 0) g.fill();
    g.stroke();
  });
}

function renderLights() {
  const list = $("lights");
  list.textContent = "";
  viewer.state.lights.forEach((light, i) => {
    const li = document.createElement("li");
    li.dataset.i = String(i);
    if (i === viewer.selected) li.className = "selected";
    li.innerHTML =
      `<label><input type="radio" name="selected" class="select"> <span class="angles"></span></label>` +
      `<input type="color" class="color" title="colour"> ` +
      `power <input type="range" class="power" min="0" max="4" step="0.05"> <output class="power-out"></output> ` +
      `<label><input type="checkbox" class="shadow"> shadow</label> ` +
      `<button type="button" class="remove">remove</button>`;
    const q = (s) => li.querySelector(s);
    q(".select").checked = i === viewer.selected;
    q(".angles").textContent = `${light.azimuth.toFixed(0)}°, ${light.elevation.toFixed(0)}°`;
    q(".color").value = hex(light.color);
    q(".power").value = String(light.power);
    q(".power-out").textContent = light.power.toFixed(2);
    q(".shadow").checked = light.shadow;
    q(".select").addEventListener("change", () => { viewer.selected = i; renderLights(); drawGizmo(); });
    q(".color").addEventListener("input", (ev) => { light.color = unhex(ev.target.value); drawGizmo(); send(); });
    q(".power").addEventListener("input", (ev) => {
      light.power = parseFloat(ev.target.value);
      q(".power-out").textContent = light.power.toFixed(2);
      send(true);
    });
    q(".power").addEventListener("change", () => send());
    q(".shadow").addEventListener("change", (ev) => { light.shadow = ev.target.checked; send(); });
    q(".remove").addEventListener("click", () => {
      viewer.state.lights.splice(i, 1);
      viewer.selected = Math.max(0, Math.min(viewer.selected, viewer.state.lights.length - 1));
      renderLights();
      drawGizmo();
      send();
    });
    list.appendChild(li);
  });
  $("add-light").disabled = viewer.state.lights.length >= viewer.maxLights;
}

function bindGlobals() {
  const s = viewer.state;
  $("add-light").addEventListener("click", () => {
    if (s.lights.length >= viewer.maxLights) return;
    s.lights.push({ azimuth: 0, elevation: 30, color: [1, 1, 1], power: 0.5, shadow: true });
    viewer.selected = s.lights.length - 1;
    renderLights();
    drawGizmo();
    send();
  });
  $("env").addEventListener("change", (ev) => { s.env = ev.target.value || null; send(); });
  $("env-rotation").addEventListener("input", (ev) => {
    s.env_rotation = parseFloat(ev.target.value);
    $("env-rotation-out").textContent = `${s.env_rotation}°`;
    send(true);
  });
  $("env-rotation").addEventListener("change", () => send());
  $("exposure").addEventListener("input", (ev) => {
    s.exposure = parseFloat(ev.target.value);
    $("exposure-out").textContent = `${s.exposure} EV`;
    send(true);
  });
  $("exposure").addEventListener("change", () => send());
  $("preset").addEventListener("change", (ev) => { s.preset = ev.target.value || null; send(); });
  $("shadows").addEventListener("change", (ev) => { s.shadows = ev.target.checked; send(); });
  $("eyes").addEventListener("change", (ev) => { s.eyes = ev.target.checked; send(); });
  $("per-vertex").addEventListener("change", (ev) => {
    s.lighting = ev.target.checked ? "vertex" : "pixel";
    send();
  });
  $("specular").addEventListener("change", (ev) => { s.specular = ev.target.value; send(); });
  $("draft").addEventListener("change", () => send());
}

function onFrame(blob) {
  const m = meta;
  meta = null;
  if (!m) return;
  createImageBitmap(blob).then((bitmap) => {
    if (m.seq !== null && m.seq < viewer.shown) return; // an older frame: dropped
    viewer.shown = m.seq === null ? viewer.shown : m.seq;
    const c = $("frame");
    if (c.width !== bitmap.width || c.height !== bitmap.height) {
      c.width = bitmap.width;
      c.height = bitmap.height;
    }
    c.getContext("2d").drawImage(bitmap, 0, 0);
    bitmap.close();
    const now = performance.now();
    const st = viewer.stats;
    st.frames += 1;
    if (st.shownAt.length >= 100000) {
      st.shownAt = [];
      st.latencies = [];
      st.renderMs = [];
    }
    st.shownAt.push(now);
    if (typeof m.t === "number") st.latencies.push(now - m.t);
    st.renderMs.push(m.ms);
    st.lastDraft = Boolean(m.draft);
    if (m.draft) st.drafts += 1;
    st.lastMs = m.ms;
    $("ms").textContent = `frame ${m.ms.toFixed(1)} ms${m.draft ? " (draft)" : ""}`;
    $("plan").textContent = m.plan;
    showError("");
  });
}

function connect() {
  const url = (location.protocol === "https:" ? "wss://" : "ws://") + location.host + "/ws";
  ws = new WebSocket(url);
  ws.binaryType = "blob";
  ws.addEventListener("open", () => { $("ms").textContent = "connected"; send(); });
  ws.addEventListener("message", (ev) => {
    if (typeof ev.data !== "string") {
      onFrame(ev.data);
      return;
    }
    const msg = JSON.parse(ev.data);
    if (msg.type === "frame") meta = msg;
    else if (msg.type === "error") {
      viewer.stats.errors += 1;
      showError(msg.message);
    }
  });
  ws.addEventListener("close", () => { $("ms").textContent = "disconnected"; });
}

async function start() {
  const config = await (await fetch("/config.json")).json();
  viewer.state = config.state;
  viewer.maxLights = config.max_lights;
  viewer.state.specular = config.specular;
  $("specular").value = config.specular;
  const env = $("env");
  for (const name of config.envs) {
    const o = document.createElement("option");
    o.value = name;
    o.textContent = name;
    env.appendChild(o);
  }
  $("frame").width = config.size[0];
  $("frame").height = config.size[1];
  dragOn($("frame"), anglesAt);
  dragOn($("gizmo"), anglesAt);
  bindGlobals();
  renderLights();
  drawGizmo();
  connect();
}

start();
