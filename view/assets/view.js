// The platoon view: one WebSocket (/ws) brings the run, history columns and
// frames (docs/view.md); this script draws them. No library, no build step.
"use strict";

const VEHICLE_LENGTH = 5; // m, as in the model
const SPEED_SCALE = 30; // m/s: full shade on the ring, green in the diagram
const ROLE_COLOURS = { HV: [0, 0], LV1: [38, 92], LV2: [0, 75], PV: [221, 83] };

const view = {
  spec: null,
  origin: null,
  every: 1,
  columns: [],
  frame: null,
  end: null,
  chosen: 0,
  playing: false,
  socket: null,
  pending: false,
  dragging: false,
  drawnColumns: 0,
  frames: 0,
};

const $ = (id) => document.getElementById(id);

// ---------------------------------------------------------------- socket

function connect() {
  const socket = new WebSocket(`ws://${location.host}/ws`);
  view.socket = socket;
  socket.onmessage = (event) => receive(JSON.parse(event.data));
  socket.onclose = () => {
    if (!view.end) setState("disconnected (the page keeps what it received)");
  };
}

function request(message) {
  if (view.socket && view.socket.readyState === WebSocket.OPEN) {
    view.socket.send(JSON.stringify(message));
  }
}

function receive(message) {
  switch (message.type) {
    case "run":
      view.spec = message.spec;
      view.origin = message.origin;
      view.every = message.every;
      setUp();
      break;
    case "columns":
      for (const column of message.columns) view.columns.push(column);
      break;
    case "frame":
      view.frame = message;
      view.frames++;
      document.body.dataset.frames = String(view.frames);
      break;
    case "playback":
      view.playing = message.playing;
      $("play").textContent = message.playing ? "Pause" : "Play";
      $("speed").value = String(message.speed);
      break;
    case "refused":
      console.warn("the view refused a request:", message.message);
      break;
    case "end":
      view.end = message;
      setState(message.how === "stopped" ? "run complete" : `run ${message.how}: ${message.message || ""}`);
      break;
  }
  schedule();
}

function setState(text) {
  $("state").textContent = text;
  document.body.dataset.state = text;
}

// ---------------------------------------------------------------- set-up

function setUp() {
  const spec = view.spec;
  const n = spec.vehicles.length;
  $("run").textContent = spec.run;
  $("origin").textContent = { live: "live run", bus: "run on the bus", recording: "recording" }[view.origin];
  $("vehicles").textContent = String(n);
  document.body.dataset.vehicles = String(n);
  $("vehicle").max = String(n - 1);
  setState(view.origin === "recording" ? "paused" : "running");
  if (view.origin === "recording") {
    $("playback").hidden = false;
    $("seek").max = String(spec.scenario.duration);
    $("seek").step = String(spec.dt);
  }
  const scenario = $("scenario");
  scenario.replaceChildren();
  for (const [key, value] of Object.entries(spec.scenario)) {
    const row = scenario.insertRow();
    row.insertCell().outerHTML = `<th>${key}</th>`;
    row.insertCell().textContent = typeof value === "object" ? JSON.stringify(value) : String(value);
  }
  const roster = $("roster").tBodies[0];
  roster.replaceChildren();
  for (const vehicle of spec.vehicles.slice(0, 2000)) {
    const row = roster.insertRow();
    for (const value of [vehicle.id, vehicle.role, vehicle.law, vehicle.platoon, vehicle.leader]) {
      row.insertCell().textContent = value === null || value === undefined ? "–" : String(value);
    }
  }
  if (n > 2000) roster.insertRow().insertCell().textContent = `… and ${n - 2000} more`;
  view.timespace = document.createElement("canvas");
  view.timespace.width = $("timespace").width;
  view.timespace.height = $("timespace").height;
  view.drawnColumns = 0;
  choose(0);
}

// ---------------------------------------------------------------- drawing

function schedule() {
  if (!view.pending) {
    view.pending = true;
    requestAnimationFrame(render);
  }
}

function render() {
  view.pending = false;
  if (!view.spec) return;
  drawNewColumns();
  const frame = view.frame;
  if (frame) {
    showStatus(frame);
    showFigures(frame.figures, frame.t, frame.since);
  }
  drawRing();
  drawTimespace();
  drawVehicle();
}

function showStatus(frame) {
  const steps = view.spec.steps;
  $("step").textContent = `${frame.step} / ${steps}`;
  $("time").textContent = `${frame.t.toFixed(1)} s`;
  $("rate").textContent = frame.rate == null ? "–" : Math.round(frame.rate).toLocaleString("en");
  document.body.dataset.step = String(frame.step);
  document.body.dataset.t = String(frame.t);
  if (view.origin === "recording" && !view.dragging) $("seek").value = String(frame.t);
}

function showFigures(f, t, since) {
  $("figures-title").textContent =
    since > 0 ? `Summary since ${(since * view.spec.dt).toFixed(1)} s (the view joined the run then)` : "Summary so far";
  const warmup = view.spec.scenario.warmup;
  const waiting = t <= warmup ? `warm-up until ${warmup} s` : "–";
  const perKm = (value, digits) => (value == null ? waiting : `${value.toPrecision(digits)} g/km`);
  $("mean-speed").textContent =
    t <= warmup ? waiting : `${f.mean_speed.toFixed(2)} m/s (${(f.mean_speed * 3.6).toFixed(1)} km/h)`;
  $("fuel").textContent = perKm(f.fuel_g_per_km, 4);
  $("co2").textContent = perKm(f.co2_g_per_km, 4);
  $("nox").textContent = perKm(f.nox_g_per_km, 3);
  $("voc").textContent = perKm(f.voc_g_per_km, 3);
  $("pm").textContent = perKm(f.pm_g_per_km, 3);
  $("collisions").textContent = String(f.collisions);
  $("min-gap").textContent = f.min_gap == null ? "–" : `${f.min_gap.toFixed(2)} m`;
}

function shade(role, v) {
  const [hue, saturation] = ROLE_COLOURS[role] || [0, 0];
  const f = Math.min(1, Math.max(0, v / SPEED_SCALE));
  return `hsl(${hue} ${saturation}% ${70 - 42 * f}%)`;
}

function speedColour(v) {
  const f = Math.min(1, Math.max(0, v / SPEED_SCALE));
  return `hsl(${Math.round(120 * f)} 85% 45%)`;
}

function ringGeometry() {
  const canvas = $("ring");
  return { canvas, cx: canvas.width / 2, cy: canvas.height / 2, r: canvas.width / 2 - 40 };
}

const angleOf = (x, length) => -Math.PI / 2 + (2 * Math.PI * x) / length;

function drawRing() {
  const { canvas, cx, cy, r } = ringGeometry();
  const ctx = canvas.getContext("2d");
  const length = view.spec.ring_length;
  ctx.fillStyle = "#ffffff";
  ctx.fillRect(0, 0, canvas.width, canvas.height);
  ctx.strokeStyle = "#e5e7eb";
  ctx.lineWidth = 20;
  ctx.beginPath();
  ctx.arc(cx, cy, r, 0, 2 * Math.PI);
  ctx.stroke();
  const frame = view.frame;
  let drawn = 0;
  if (frame) {
    const body = Math.max((2 * Math.PI * VEHICLE_LENGTH) / length, 5 / r);
    ctx.lineWidth = 14;
    ctx.lineCap = "butt";
    for (let i = 0; i < frame.x.length; i++) {
      const front = angleOf(frame.x[i], length);
      ctx.strokeStyle = shade(view.spec.vehicles[i].role, frame.v[i]);
      ctx.beginPath();
      ctx.arc(cx, cy, r, front - body, front);
      ctx.stroke();
      drawn++;
    }
    const chosen = angleOf(frame.x[view.chosen] - VEHICLE_LENGTH / 2, length);
    ctx.fillStyle = "#111827";
    ctx.beginPath();
    const tip = r + 13;
    ctx.moveTo(cx + tip * Math.cos(chosen), cy + tip * Math.sin(chosen));
    ctx.lineTo(cx + (tip + 10) * Math.cos(chosen + 0.03), cy + (tip + 10) * Math.sin(chosen + 0.03));
    ctx.lineTo(cx + (tip + 10) * Math.cos(chosen - 0.03), cy + (tip + 10) * Math.sin(chosen - 0.03));
    ctx.fill();
    ctx.fillStyle = "#1f2937";
    ctx.textAlign = "center";
    ctx.font = "600 28px system-ui, sans-serif";
    ctx.fillText(`${frame.t.toFixed(1)} s`, cx, cy - 6);
    ctx.font = "15px system-ui, sans-serif";
    ctx.fillStyle = "#6b7280";
    const mean = frame.v.reduce((sum, v) => sum + v, 0) / frame.v.length;
    ctx.fillText(`${(mean * 3.6).toFixed(1)} km/h mean now · ${length} m ring`, cx, cy + 20);
  }
  canvas.dataset.drawn = String(drawn);
}

// The time-space diagram: plot area inside these margins.
const MARGIN = { left: 56, right: 10, top: 8, bottom: 26 };

function plotArea(canvas) {
  return {
    left: MARGIN.left,
    top: MARGIN.top,
    width: canvas.width - MARGIN.left - MARGIN.right,
    height: canvas.height - MARGIN.top - MARGIN.bottom,
  };
}

function drawNewColumns() {
  const layer = view.timespace;
  const ctx = layer.getContext("2d");
  const area = plotArea(layer);
  const duration = view.spec.scenario.duration;
  const length = view.spec.ring_length;
  const width = Math.max(1, Math.ceil((area.width * view.every * view.spec.dt) / duration));
  for (; view.drawnColumns < view.columns.length; view.drawnColumns++) {
    const column = view.columns[view.drawnColumns];
    const px = area.left + (area.width * column.t) / duration;
    for (let i = 0; i < column.x.length; i++) {
      ctx.fillStyle = speedColour(column.v[i]);
      ctx.fillRect(px, area.top + area.height * (1 - column.x[i] / length) - 1, width, 2);
    }
  }
}

function axes(ctx, area, xMax, xUnit, yMin, yMax, yUnit) {
  ctx.strokeStyle = "#9ca3af";
  ctx.lineWidth = 1;
  ctx.strokeRect(area.left + 0.5, area.top + 0.5, area.width, area.height);
  ctx.fillStyle = "#6b7280";
  ctx.font = "11px system-ui, sans-serif";
  ctx.textAlign = "center";
  for (let i = 0; i <= 5; i++) {
    const x = area.left + (area.width * i) / 5;
    ctx.fillText(`${Math.round((xMax * i) / 5)} ${xUnit}`, x, area.top + area.height + 15);
  }
  ctx.textAlign = "right";
  for (let i = 0; i <= 2; i++) {
    const y = area.top + area.height * (1 - i / 2);
    const value = yMin + ((yMax - yMin) * i) / 2;
    ctx.fillText(`${Math.round(value)} ${yUnit}`, area.left - 4, y + 4);
  }
}

function cursor(ctx, area, t, duration) {
  const x = area.left + (area.width * t) / duration;
  ctx.strokeStyle = "#111827";
  ctx.lineWidth = 1;
  ctx.beginPath();
  ctx.moveTo(x + 0.5, area.top);
  ctx.lineTo(x + 0.5, area.top + area.height);
  ctx.stroke();
}

function drawTimespace() {
  const canvas = $("timespace");
  const ctx = canvas.getContext("2d");
  const area = plotArea(canvas);
  const duration = view.spec.scenario.duration;
  ctx.fillStyle = "#ffffff";
  ctx.fillRect(0, 0, canvas.width, canvas.height);
  ctx.drawImage(view.timespace, 0, 0);
  axes(ctx, area, duration, "s", 0, view.spec.ring_length, "m");
  if (view.frame) cursor(ctx, area, view.frame.t, duration);
}

function drawVehicle() {
  const canvas = $("vehicle-plot");
  const ctx = canvas.getContext("2d");
  ctx.fillStyle = "#ffffff";
  ctx.fillRect(0, 0, canvas.width, canvas.height);
  const i = view.chosen;
  const duration = view.spec.scenario.duration;
  const points = view.columns.map((c) => [c.t, c.v[i], c.gap[i]]);
  if (view.frame && view.origin !== "recording") {
    points.push([view.frame.t, view.frame.v[i], view.frame.gap[i]]);
  }
  const half = (canvas.height - 10) / 2;
  const panels = [
    { top: 4, series: 1, unit: "m/s", colour: "#2563eb" },
    { top: half + 6, series: 2, unit: "m", colour: "#059669" },
  ];
  for (const panel of panels) {
    const area = { left: MARGIN.left, top: panel.top, width: canvas.width - MARGIN.left - MARGIN.right, height: half - 22 };
    const values = points.map((p) => p[panel.series]);
    const low = Math.min(0, ...values);
    const high = Math.max(1, ...values);
    axes(ctx, area, duration, "s", low, high, panel.unit);
    ctx.strokeStyle = panel.colour;
    ctx.lineWidth = 1.5;
    ctx.beginPath();
    points.forEach((p, k) => {
      const x = area.left + (area.width * p[0]) / duration;
      const y = area.top + area.height * (1 - (p[panel.series] - low) / (high - low));
      if (k === 0) ctx.moveTo(x, y);
      else ctx.lineTo(x, y);
    });
    ctx.stroke();
    if (view.frame) cursor(ctx, area, view.frame.t, duration);
  }
}

// ---------------------------------------------------------------- input

function choose(i) {
  const n = view.spec.vehicles.length;
  view.chosen = Math.min(n - 1, Math.max(0, i | 0));
  $("vehicle").value = String(view.chosen);
  const vehicle = view.spec.vehicles[view.chosen];
  $("vehicle-label").textContent = `${vehicle.role}, ${vehicle.law}`;
  schedule();
}

// The vehicle under the pointer on the ring, if one is near.
function vehicleAt(event) {
  const { canvas, cx, cy, r } = ringGeometry();
  const frame = view.frame;
  if (!frame) return null;
  const bounds = canvas.getBoundingClientRect();
  const x = ((event.clientX - bounds.left) * canvas.width) / bounds.width - cx;
  const y = ((event.clientY - bounds.top) * canvas.height) / bounds.height - cy;
  if (Math.abs(Math.hypot(x, y) - r) > 20) return null;
  const length = view.spec.ring_length;
  const turn = (Math.atan2(y, x) + Math.PI / 2) / (2 * Math.PI);
  const place = (((turn % 1) + 1) % 1) * length;
  let best = null;
  let bestDistance = Infinity;
  for (let i = 0; i < frame.x.length; i++) {
    const middle = frame.x[i] - VEHICLE_LENGTH / 2;
    const d = Math.abs(((place - middle + 1.5 * length) % length) - length / 2);
    if (d < bestDistance) {
      best = i;
      bestDistance = d;
    }
  }
  return (bestDistance / length) * 2 * Math.PI * r < 14 ? best : null;
}

function hover(event) {
  const tooltip = $("tooltip");
  const i = vehicleAt(event);
  if (i === null) {
    tooltip.hidden = true;
    return;
  }
  const vehicle = view.spec.vehicles[i];
  const frame = view.frame;
  tooltip.textContent = [
    `vehicle ${i}  ${vehicle.role}  ${vehicle.law}`,
    `speed ${frame.v[i].toFixed(2)} m/s (${(frame.v[i] * 3.6).toFixed(1)} km/h)`,
    `gap ${frame.gap[i].toFixed(2)} m`,
    `platoon ${vehicle.platoon === null ? "none (HV)" : vehicle.platoon}`,
  ].join("\n");
  const figure = $("ring-figure").getBoundingClientRect();
  tooltip.style.left = `${event.clientX - figure.left + 14}px`;
  tooltip.style.top = `${event.clientY - figure.top + 14}px`;
  tooltip.hidden = false;
}

$("ring").addEventListener("mousemove", hover);
$("ring").addEventListener("mouseleave", () => ($("tooltip").hidden = true));
$("ring").addEventListener("click", (event) => {
  const i = vehicleAt(event);
  if (i !== null) choose(i);
});
$("vehicle").addEventListener("change", () => choose(Number($("vehicle").value)));
$("play").addEventListener("click", () => request({ play: !view.playing }));
$("speed").addEventListener("change", () => request({ speed: Number($("speed").value) }));
$("seek").addEventListener("input", () => {
  view.dragging = true;
  request({ seek: Number($("seek").value) });
});
$("seek").addEventListener("change", () => (view.dragging = false));
$("seek-to").addEventListener("change", () => {
  const value = $("seek-to").value.trim();
  if (value !== "" && Number.isFinite(Number(value))) request({ seek: Number(value) });
});

connect();
