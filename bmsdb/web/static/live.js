// The live page: rows of Z and Z* and poses arrive over a WebSocket and are
// drawn as they come (the rolling triangle, the stick figure, the event log).
"use strict";

const THETA_MAX = 30;  // degrees: black at and beyond, as the clip page's default
const live = { take: null, rows: [], frames: 0, events: 0, span: 300 };

function connect() {
  const scheme = location.protocol === "https:" ? "wss" : "ws";
  const socket = new WebSocket(`${scheme}://${location.host}/live/ws`);
  socket.onopen = () => status("connected, waiting for a take");
  socket.onclose = () => { status("disconnected; reconnecting…"); setTimeout(connect, 1000); };
  socket.onmessage = (m) => receive(JSON.parse(m.data));
}

function status(text) { document.getElementById("status").textContent = text; }

function receive(msg) {
  if (msg.type === "take") {
    live.take = msg;
    live.rows = [];
    status(`${msg.name}: ${msg.fps} fps, analysed at ${msg.rate.toFixed(1)} Hz, window ${(msg.window / msg.rate).toFixed(0)} s`);
  } else if (msg.type === "row") {
    live.rows.push(msg);
    if (live.rows.length > live.span) live.rows.shift();
    live.frames += 1;
    live.pose = msg.pose;
    live.t = msg.t;
    scheduleDraw();
  } else if (msg.type === "event") {
    logEvent(msg.event);
  }
}

let pending = false;
function scheduleDraw() {
  if (pending) return;
  pending = true;
  requestAnimationFrame(() => { pending = false; drawSpectrum(); drawFigure(); });
}

function shade(tenths) {
  const theta = tenths / 10;
  return theta >= THETA_MAX ? 0 : Math.round(255 * (1 - theta / THETA_MAX));
}

// The triangle turned 45°: a pair (i, j) sits at x = (i + j) / 2, y = (j − i) / 2
// above the identity axis, so each new row is a line rising to the left from the
// right edge, and older frames scroll left.
function drawSpectrum() {
  const canvas = document.getElementById("spectrum");
  const w = canvas.width, h = canvas.height;
  const ctx = canvas.getContext("2d");
  const image = ctx.createImageData(w, h);
  const rows = live.rows, n = rows.length;
  const last = n ? rows[n - 1].frame : 0;
  for (let k = 0; k < n; k++) {
    const row = rows[k], j = row.frame;
    for (let lag = 0; lag < row.z.length && lag < 2 * h; lag++) {
      const x = Math.round(w - 1 - (last - j) - lag / 2), y = h - 1 - Math.floor(lag / 2);
      if (x < 0 || y < 0) continue;
      const p = 4 * (y * w + x);
      image.data[p] = shade(row.z[lag]);
      image.data[p + 1] = image.data[p + 2] = shade(row.zs[lag]);
      image.data[p + 3] = 255;
    }
  }
  ctx.putImageData(image, 0, 0);
  document.getElementById("clock").textContent = live.t !== undefined ? `t = ${live.t.toFixed(2)} s, ${live.frames} rows` : "";
}

function drawFigure() {
  const canvas = document.getElementById("figure");
  const ctx = canvas.getContext("2d");
  ctx.clearRect(0, 0, canvas.width, canvas.height);
  if (!live.pose || !live.take) return;
  const pose = live.pose, parents = live.take.parents;
  let minY = Infinity, maxY = -Infinity, cx = 0;
  for (const [x, y] of pose) { minY = Math.min(minY, y); maxY = Math.max(maxY, y); cx += x; }
  cx /= pose.length;
  const scale = 0.8 * canvas.height / Math.max(60, maxY - minY);
  const X = (x) => canvas.width / 2 - (x - cx) * scale;   // the subject faces us: their left on our right
  const Y = (y) => canvas.height - 20 - (y - minY) * scale;
  ctx.strokeStyle = "#1d1d1b";
  ctx.lineWidth = 2;
  ctx.beginPath();
  for (let k = 1; k < pose.length; k++) {
    const p = parents[k];
    if (p < 0) continue;
    ctx.moveTo(X(pose[p][0]), Y(pose[p][1]));
    ctx.lineTo(X(pose[k][0]), Y(pose[k][1]));
  }
  ctx.stroke();
}

function seconds(pair) { return pair ? `${pair[0].toFixed(2)}–${pair[1].toFixed(2)} s` : ""; }

function logEvent(e) {
  const item = document.createElement("li");
  let text = `${e.t.toFixed(2)} s  ${e.event}`;
  if (e.motif) text += ` ${e.motif.replace(/_/g, " ")} ${seconds(e.interval)}` +
    (e.partner ? ` ↔ ${seconds(e.partner)}` : "") + (e.score !== undefined ? ` (${e.score.toFixed(2)})` : "");
  if (e.event === "match") text += ` ${e.reflected ? "mirrored " : ""}${e.clip} ${seconds(e.at)} (${e.distance_deg}°)`;
  if (e.event === "error" || e.event === "dropped") text += ` ${e.message}`;
  if (e.event === "take") text += ` ${e.state} ${e.name || ""}`;
  item.textContent = text;
  item.className = e.event;
  item.dataset.event = e.event;
  if (e.motif) item.dataset.motif = e.motif;
  const log = document.getElementById("log");
  log.prepend(item);
  live.events += 1;
  while (log.children.length > 300) log.lastChild.remove();
}

connect();
