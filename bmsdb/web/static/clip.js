// The clip page: spectrum (triangle and square views), motif timeline, stick-
// figure player, poses at a point of the spectrum, phrase queries and the
// cross-spectrum against a hit. Everything comes from the JSON API.
"use strict";

// Poses the page holds at most per clip: longer clips come a sample every few frames.
const MAX_POSES = 36000;

const page = {
  name: decodeURIComponent(location.pathname.replace(/^\/clip\//, "")),
  info: null,
  poses: null,              // this clip's Poses
  others: new Map(),        // other clips' Poses, for the cross-spectrum
  motifs: null,
  theta: 30,
  frame: 0,
  playing: false,
  speed: 1,
  selection: null,          // [start, end) frames
  pair: null,               // {fig, i, j}: the point shown in the pose panel
  pinned: false,
  camera: new OrbitCamera(0.6, 0.25, 2.6),
  compareCamera: Object.assign(new OrbitCamera(0.45, 0.12, 2.1), { target: [0, 0.95, 0] }),
  hoverSeq: 0,
  lastHits: [],
  figures: {},
};

// What the benchmark and the browser test read.
window.bmsdbTimings = {};
window.bmsdbStats = { distance: [], hover: [], query: [] };

const api = bmsdb.clipApi(page.name);
const $ = (id) => document.getElementById(id);

// ---- loading ----------------------------------------------------------------------
function figure(id, kind) {
  const box = $(id);
  return { kind, box, img: box.querySelector("img"), overlay: box.querySelector("canvas"), meta: null };
}

async function loadSpectrum(fig, url) {
  fig.meta = await bmsdb.json(url.replace(/\.png(\?|$)/, "$1"));
  fig.img.src = url;
  await fig.img.decode();
  layoutOverlay(fig);
}

function spectrumUrl(view) {
  return `${api}/spectrum.png${bmsdb.query({ view, theta_max: page.theta })}`;
}

async function load() {
  $("clip-name").textContent = page.name;
  document.title = `bmsdb — ${page.name}`;
  page.figures.tri = figure("tri-figure", "self");
  page.figures.sq = figure("sq-figure", "self");
  page.figures.cross = figure("cross-figure", "cross");
  // all at once: the server builds the clip's view once for all of them
  const info = bmsdb.json(api);
  const poses = Promise.all([info, posesOf(api)]);
  const tri = loadSpectrum(page.figures.tri, spectrumUrl("triangle"));
  const sq = loadSpectrum(page.figures.sq, spectrumUrl("square"));
  const motifs = Promise.all([bmsdb.json(`${api}/motifs`), bmsdb.loadMotifs()]).then(([m]) => m);
  const relations = bmsdb.loadRelations().catch(() => null);
  try {
    page.info = await info;
    showHeader(page.info);
    showSymmetry(page.info);
    relations.then(() => showFamilies(page.info));
    page.poses = makePoses(...(await poses));
    initPlayer();
    window.bmsdbTimings.player = performance.now();
    await Promise.all([tri, sq]);
    window.bmsdbTimings.spectrum = performance.now();
  } catch (e) {
    bmsdb.showError("error", e);
    return;
  }
  initSpectrum(page.figures.tri);
  initSpectrum(page.figures.sq);
  initSpectrum(page.figures.cross);
  initTimeline();
  initQuery();
  window.bmsdbTimings.ready = performance.now();
  document.body.dataset.ready = "1";
  applyHash();
  try {
    page.motifs = await motifs;
    $("motif-status").textContent = page.motifs.source === "analysis"
      ? "motifs analysed by the server (the catalogue holds none for this clip)" : "";
  } catch (e) {
    $("motif-status").textContent = `motifs: ${e.message}`;
    page.motifs = { segments: [], motifs: [] };
  }
  drawTimeline();
  document.body.dataset.motifs = "1";
}

function posesOf(url) {
  return bmsdb.bytes(`${url}/poses${bmsdb.query({ format: "f32", max: MAX_POSES })}`);
}

function makePoses(info, answer) {
  const step = Number(answer.headers.get("X-Bmsdb-Step")) || 1;
  return new Poses(info.name, info.fps, skeletonOf(info), new Float32Array(answer.data), info.frames, step);
}

function skeletonOf(info) {
  return new Skeleton(info.skeleton_bones, info.parents, info.bone_twins);
}

function showHeader(info) {
  const meta = info.metadata || {};
  $("clip-meta").textContent = [meta.description, meta.subject_description && `subject ${info.subject}: ${meta.subject_description}`,
    `${info.frames.toLocaleString("en")} frames at ${info.fps} fps`, bmsdb.seconds(info.duration_s)]
    .filter(Boolean).join(" · ");
}

// the symmetry figures stored on ingest for a gait (bmsdb.symmetry), if any
function showSymmetry(info) {
  const doc = info.symmetry;
  if (!doc) return;
  $("symmetry-box").hidden = false;
  const a = doc.affected;
  $("symmetry-summary").textContent = `${doc.cycles} strides of ${doc.stride_s.toFixed(2)} s · ` +
    (a ? `affected: ${a.side} ${a.part}` : "no part below its healthy range");
  const table = $("symmetry-parts");
  table.replaceChildren();
  for (const p of doc.parts) {
    const row = table.insertRow();
    row.insertCell().textContent = p.part;
    const bar = row.insertCell();
    const fill = document.createElement("span");
    fill.className = "symmetry-bar";
    fill.style.width = `${Math.round(100 * p.symmetry)}px`;
    bar.append(fill);
    row.insertCell().textContent = `${p.symmetry.toFixed(2)} (${p.ci[0].toFixed(2)}–${p.ci[1].toFixed(2)})`;
  }
}

// the families (bmsdb discover) with members in this clip, each linking to the
// families page; a member's button selects its stretch here
function showFamilies(info) {
  const families = info.families;
  if (families === null || families === undefined) return;   // discovery has not run
  $("families-box").hidden = false;
  $("families-summary").textContent = families.length
    ? `In ${families.length} famil${families.length === 1 ? "y" : "ies"} of recurring phrases:`
    : "In no family of recurring phrases.";
  const list = $("families-list");
  list.replaceChildren(...families.map((f) => {
    const chips = bmsdb.el("span", { class: "chips" });
    for (const r of bmsdb.RELATIONS.filter((n) => f.relations.includes(n))) chips.append(bmsdb.relationChip(r));
    const here = bmsdb.el("span", { class: "family-here" }, "here: ");
    for (const m of f.here) {
      here.append(bmsdb.el("button", {
        type: "button", class: "member-button", dataset: { start: m.start, end: m.end },
        title: m.index === 0 ? "the family's first member" : `${m.relation} of the first member (${f.first.clip} `
          + `${f.first.start_s.toFixed(2)}–${f.first.end_s.toFixed(2)} s)`,
        text: `${m.start_s.toFixed(2)}–${m.end_s.toFixed(2)} s` + (m.index === 0 ? " (first)" : ` (${m.relation})`),
        onclick: () => { if (page.poses) { setSelection(m.start, m.end); setFrame(m.start); } },
      }));
    }
    return bmsdb.el("li", { dataset: { family: f.id } },
      bmsdb.el("a", { class: "family-link", href: bmsdb.familyPage(f.id), text: `Family ${f.id}` }),
      ` · ${f.size} members · ${bmsdb.seconds(f.length_s)} `, chips, here);
  }));
}

async function otherPoses(name) {
  if (name === page.name) return page.poses;
  if (!page.others.has(name)) {
    const url = bmsdb.clipApi(name);
    const [info, answer] = await Promise.all([bmsdb.json(url), posesOf(url)]);
    page.others.set(name, makePoses(info, answer));
  }
  return page.others.get(name);
}

// ---- spectrum pictures: pixels <-> frames -------------------------------------------
function toImage(fig, clientX, clientY) {
  const r = fig.img.getBoundingClientRect();
  return [(clientX - r.left) * fig.img.naturalWidth / r.width, (clientY - r.top) * fig.img.naturalHeight / r.height];
}

function blockFrame(b, block, frames) {
  return Math.min(frames - 1, b * block + Math.floor(block / 2));
}

// Image pixel -> frames (i of the rows' clip, j of the columns' clip), or null.
function framesAt(fig, X, Y) {
  const m = fig.meta;
  const [x0, y0, x1, y1] = m.box;
  const x = X - x0, r = Y - y0;
  if (x < 0 || r < 0 || X >= x1 || Y >= y1) return null;
  let bi, bj;
  if (m.view === "triangle") {
    // the upper triangle turned 45° (bmsdb.picture.triangle_pixels)
    const t = (x + 0.5) / m.scale, h = (y1 - y0 - 1 - r) / m.scale;
    bi = Math.floor(t - h); bj = Math.floor(t + h);
    if (bi < 0 || bj >= m.pixels[0]) return null;
  } else {
    bi = Math.floor(r / m.scale); bj = Math.floor(x / m.scale);
  }
  return { i: blockFrame(bi, m.block, m.frames), j: blockFrame(bj, m.block, m.vs_frames) };
}

// Frames -> image pixel (the inverse, at the middle of the pixel).
function pointOf(fig, i, j) {
  const m = fig.meta;
  const [x0, y0, x1, y1] = m.box;
  const bi = (i + 0.5) / m.block, bj = (j + 0.5) / m.block;
  if (m.view === "triangle") {
    const lo = Math.min(bi, bj), hi = Math.max(bi, bj);
    const t = (lo + hi) / 2, h = (hi - lo) / 2;
    return [x0 + t * m.scale - 0.5, y1 - 1 - h * m.scale];
  }
  return [x0 + bj * m.scale, y0 + bi * m.scale];
}

// The triangle is shown down to its time axis only, so the motif timeline sits
// right under it; the square view below carries the legend.
const AXIS_H = 40;

function layoutOverlay(fig) {
  const c = fig.overlay;
  c.width = fig.img.clientWidth;
  c.height = fig.img.clientHeight;
  if (fig === page.figures.tri && fig.meta) {
    const r = fig.img.clientWidth / fig.img.naturalWidth;
    fig.box.style.height = `${Math.round((fig.meta.box[3] + AXIS_H) * r)}px`;
  }
  drawOverlay(fig);
}

function drawOverlay(fig) {
  const c = fig.overlay;
  if (!fig.meta || !c.width) return;
  const ctx = c.getContext("2d");
  ctx.clearRect(0, 0, c.width, c.height);
  const sx = c.width / fig.img.naturalWidth, sy = c.height / fig.img.naturalHeight;
  const at = (p) => [p[0] * sx, p[1] * sy];
  const self = fig.kind === "self";
  const [x0, , x1, y1] = fig.meta.box;
  if (self && page.selection) {
    // the pairs inside the selection: a triangle (or square) of the picture
    const [s, e] = page.selection;
    ctx.strokeStyle = "rgba(255, 215, 0, 0.95)";
    ctx.lineWidth = 1.5;
    ctx.beginPath();
    const corners = fig.meta.view === "triangle"
      ? [pointOf(fig, s, s), pointOf(fig, s, e - 1), pointOf(fig, e - 1, e - 1)]
      : [pointOf(fig, s, s), pointOf(fig, s, e - 1), pointOf(fig, e - 1, e - 1), pointOf(fig, e - 1, s)];
    corners.map(at).forEach((p, k) => (k ? ctx.lineTo(p[0], p[1]) : ctx.moveTo(p[0], p[1])));
    ctx.closePath();
    ctx.stroke();
  }
  if (self && fig.meta.view === "triangle" && page.poses) {
    const p = at(pointOf(fig, page.frame, page.frame));
    ctx.fillStyle = "rgba(255, 215, 0, 0.95)";
    ctx.fillRect(p[0] - 1, y1 * sy - 10, 2, 10);
  }
  if (page.pair && page.pair.fig === fig) {
    const { i, j } = page.pair;
    const p = at(pointOf(fig, i, j));
    ctx.strokeStyle = page.pinned ? "#ffd700" : "#ffffff";
    ctx.lineWidth = 1.5;
    if (fig.meta.view === "triangle") {
      // the two moments on the time axis, joined to the point as in the paper
      const a = at(pointOf(fig, i, i)), b = at(pointOf(fig, j, j));
      ctx.setLineDash([4, 3]);
      ctx.beginPath(); ctx.moveTo(a[0], a[1]); ctx.lineTo(p[0], p[1]); ctx.lineTo(b[0], b[1]); ctx.stroke();
      ctx.setLineDash([]);
    } else {
      ctx.setLineDash([4, 3]);
      ctx.beginPath();
      ctx.moveTo(x0 * sx, p[1]); ctx.lineTo(x1 * sx, p[1]);
      ctx.moveTo(p[0], fig.meta.box[1] * sy); ctx.lineTo(p[0], y1 * sy);
      ctx.stroke();
      ctx.setLineDash([]);
    }
    ctx.beginPath(); ctx.arc(p[0], p[1], 6, 0, 2 * Math.PI); ctx.stroke();
  }
}

function redrawOverlays() {
  for (const fig of Object.values(page.figures)) drawOverlay(fig);
}

function initSpectrum(fig) {
  fig.img.addEventListener("mousemove", (e) => {
    if (page.pinned || !fig.meta) return;
    const f = framesAt(fig, ...toImage(fig, e.clientX, e.clientY));
    if (f) showPair(fig, f.i, f.j, e.timeStamp);
  });
  fig.img.addEventListener("click", (e) => {
    if (!fig.meta) return;
    const f = framesAt(fig, ...toImage(fig, e.clientX, e.clientY));
    if (!f) return;
    page.pinned = !(page.pinned && page.pair && page.pair.fig === fig && page.pair.i === f.i && page.pair.j === f.j);
    showPair(fig, f.i, f.j, e.timeStamp);
    if (fig.kind === "self") setFrame(f.i);
  });
}

// ---- poses at a point -----------------------------------------------------------------
async function showPair(fig, i, j, eventTime) {
  const seq = ++page.hoverSeq;
  const a = page.poses;
  const bName = fig.kind === "cross" ? fig.meta.vs : page.name;
  const b = bName === page.name ? a : page.others.get(bName);
  if (!b) return;
  page.pair = { fig, i, j };
  const cam = page.compareCamera;
  drawFigure($("pose-i"), a.bodyFrame(i), a.skeleton, cam, { groundSize: 1 });
  drawFigure($("pose-j"), b.bodyFrame(j), b.skeleton, cam, { groundSize: 1 });
  drawFigure($("pose-m"), b.bodyFrame(j, true), b.skeleton, cam, { groundSize: 1 });
  const label = (poses, t) => (poses === a && fig.kind === "self" ? "" : `${poses.name} `) + bmsdb.seconds(t / poses.fps);
  $("cap-i").textContent = `Ψ(tᵢ): ${label(a, i)} (frame ${i})`;
  $("cap-j").textContent = `Ψ(tⱼ): ${label(b, j)} (frame ${j})`;
  $("cap-m").textContent = `Ψ*(tⱼ): mirrored`;
  const panel = $("compare");
  panel.dataset.i = i; panel.dataset.j = j; panel.dataset.vs = bName;
  redrawOverlays();  // the marker moves, maybe from another picture
  drawTimeline();
  const started = performance.now();
  try {
    const d = await bmsdb.json(`${api}/distance${bmsdb.query({ i, j, vs: bName === page.name ? "" : bName })}`);
    const now = performance.now();
    window.bmsdbStats.distance.push(now - started);
    if (eventTime !== undefined) window.bmsdbStats.hover.push(now - eventTime);
    if (seq !== page.hoverSeq) return;  // the pointer has moved on
    $("distance").replaceChildren(
      bmsdb.el("span", { class: "z" }, `θ(Ψᵢ, Ψⱼ) = ${d.theta_deg.toFixed(1)}°`),
      bmsdb.el("span", { class: "zs" }, `θ(Ψᵢ, Ψ*ⱼ) = ${d.theta_star_deg.toFixed(1)}°`),
      bmsdb.el("span", { class: "small" }, `Z = ${d.z.toFixed(4)}, Z* = ${d.z_star.toFixed(4)}${page.pinned ? " · pinned (click again or Esc to release)" : ""}`));
    panel.dataset.theta = d.theta_deg; panel.dataset.thetaStar = d.theta_star_deg;
  } catch (e) {
    if (seq === page.hoverSeq) bmsdb.showError($("distance"), e);
  }
}

// ---- the player ------------------------------------------------------------------------
function initPlayer() {
  const canvas = $("player");
  const scrub = $("scrub");
  scrub.max = page.poses.frames - 1;
  // face the subject at the first frame, a little from its left
  page.camera.yaw = page.poses.heading(0) + 0.6;
  page.camera.attach(canvas, drawPlayer);
  scrub.addEventListener("input", () => setFrame(Number(scrub.value)));
  $("play").addEventListener("click", () => (page.playing ? pause() : play()));
  $("speed").addEventListener("change", (e) => { page.speed = Number(e.target.value); });
  $("follow").addEventListener("change", drawPlayer);
  document.addEventListener("keydown", (e) => {
    if (e.target.closest("input, select, textarea")) return;
    if (e.key === " ") { e.preventDefault(); page.playing ? pause() : play(); }
    if (e.key === "Escape" && page.pinned) { page.pinned = false; redrawOverlays(); }
  });
  window.addEventListener("resize", () => { for (const f of Object.values(page.figures)) layoutOverlay(f); drawTimeline(); });
  setFrame(0);
}

function setFrame(f) {
  page.frame = Math.max(0, Math.min(page.poses.frames - 1, Math.round(f)));
  $("scrub").value = page.frame;
  drawPlayer();
  drawTimeline();
  drawOverlay(page.figures.tri);
}

function drawPlayer() {
  const p = page.poses;
  const pose = p.frame(page.frame);
  if ($("follow").checked) {
    page.camera.target = [pose[0], 0.9, pose[2]];
  } else if (!page.centre) {
    let x = 0, z = 0;
    for (let t = 0; t < p.frames; t += p.step) { x += p.frame(t)[0]; z += p.frame(t)[2]; }
    const n = Math.ceil(p.frames / p.step);
    page.centre = [x / n, 0.9, z / n];
  }
  if (!$("follow").checked) page.camera.target = page.centre;
  drawFigure($("player"), pose, p.skeleton, page.camera, { groundSize: 4 });
  $("clock").textContent = `${bmsdb.seconds(page.frame / p.fps)} of ${bmsdb.seconds(p.frames / p.fps)} · frame ${page.frame}`;
}

function play() {
  page.playing = true;
  $("play").textContent = "Pause";
  let last = performance.now();
  let position = page.frame;
  const step = (now) => {
    if (!page.playing) return;
    position += ((now - last) / 1000) * page.poses.fps * page.speed;
    last = now;
    if (position >= page.poses.frames) position = 0;
    setFrame(Math.floor(position));
    requestAnimationFrame(step);
  };
  requestAnimationFrame(step);
}

function pause() {
  page.playing = false;
  $("play").textContent = "Play";
}

// ---- the motif timeline -------------------------------------------------------------------
const ROW_H = 15;

function timelineRows() {
  const present = new Set((page.motifs ? page.motifs.motifs : []).map((m) => m.motif));
  return ["segments", ...bmsdb.MOTIFS.filter((m) => present.has(m))];
}

// The timeline spans the triangle's time axis, pixel for pixel.
function timelineScale() {
  const fig = page.figures.tri;
  const m = fig.meta;
  const r = fig.img.clientWidth / fig.img.naturalWidth;
  return { left: m.box[0] * r, width: (m.box[2] - m.box[0]) * r, frames: m.pixels[0] * m.block };
}

function drawTimeline() {
  const canvas = $("timeline");
  if (!page.figures.tri || !page.figures.tri.meta || !page.poses) return;
  const { left, width, frames } = timelineScale();
  const rows = timelineRows();
  canvas.style.marginLeft = `${left}px`;
  canvas.width = Math.max(10, Math.round(width));
  canvas.height = rows.length * ROW_H + 4;
  const ctx = canvas.getContext("2d");
  const x = (f) => (f / frames) * canvas.width;
  ctx.fillStyle = "#f4f4ef";
  ctx.fillRect(0, 0, canvas.width, canvas.height);
  ctx.font = "10px sans-serif";
  const motifs = page.motifs || { segments: [], motifs: [] };
  rows.forEach((row, k) => {
    const y = k * ROW_H + 2;
    if (row === "segments") {
      motifs.segments.forEach((s, n) => {
        ctx.fillStyle = n % 2 ? "#c9c9bd" : "#deded3";
        ctx.fillRect(x(s.start), y, x(s.end) - x(s.start), ROW_H - 3);
      });
    } else {
      ctx.fillStyle = bmsdb.MOTIF_COLOURS[row];
      for (const m of motifs.motifs.filter((m) => m.motif === row)) {
        ctx.globalAlpha = 0.45 + 0.55 * Math.min(1, Math.max(0, m.score));
        ctx.fillRect(x(m.start), y, Math.max(2, x(m.end) - x(m.start)), ROW_H - 3);
        if (m.partner_start !== null && m.partner_start !== undefined) {
          ctx.globalAlpha = 1;
          ctx.strokeStyle = bmsdb.MOTIF_COLOURS[row];
          ctx.strokeRect(x(m.partner_start) + 0.5, y + 0.5, Math.max(2, x(m.partner_end) - x(m.partner_start)) - 1, ROW_H - 4);
        }
      }
      ctx.globalAlpha = 1;
    }
    ctx.fillStyle = "rgba(255,255,255,0.75)";
    const label = row === "segments" ? "segments" : bmsdb.motifLabel(row);
    ctx.fillRect(1, y, ctx.measureText(label).width + 6, ROW_H - 3);
    ctx.fillStyle = "#222";
    ctx.fillText(label, 4, y + ROW_H - 6);
  });
  if (page.selection) {
    const [s, e] = page.selection;
    ctx.fillStyle = "rgba(255, 200, 0, 0.30)";
    ctx.fillRect(x(s), 0, x(e) - x(s), canvas.height);
    ctx.strokeStyle = "#c89600";
    ctx.strokeRect(x(s) + 0.5, 0.5, x(e) - x(s) - 1, canvas.height - 1);
  }
  if (page.pair && page.pair.fig.kind === "self") {
    ctx.fillStyle = "#000";
    for (const f of [page.pair.i, page.pair.j]) ctx.fillRect(x(f) - 0.5, 0, 1, canvas.height);
  }
  ctx.fillStyle = "#b30000";
  ctx.fillRect(x(page.frame) - 1, 0, 2, canvas.height);
}

function timelineFrame(e) {
  const r = $("timeline").getBoundingClientRect();
  const { frames } = timelineScale();
  return Math.max(0, Math.min(page.poses.frames, Math.round(((e.clientX - r.left) / r.width) * frames)));
}

function barAt(e) {
  const r = $("timeline").getBoundingClientRect();
  const row = timelineRows()[Math.floor((e.clientY - r.top - 2) / ROW_H)];
  const f = timelineFrame(e);
  if (!row || !page.motifs) return null;
  if (row === "segments") {
    const s = page.motifs.segments.find((s) => s.start <= f && f < s.end);
    return s && { label: "segment", start: s.start, end: s.end };
  }
  const m = page.motifs.motifs.find((m) => m.motif === row && m.start <= f && f < m.end);
  return m && { label: bmsdb.motifLabel(m.motif), ...m };
}

function initTimeline() {
  const canvas = $("timeline");
  const tip = $("timeline-tip");
  let down = null;
  canvas.addEventListener("pointerdown", (e) => { down = timelineFrame(e); canvas.setPointerCapture(e.pointerId); });
  canvas.addEventListener("pointermove", (e) => {
    if (down !== null) {
      const f = timelineFrame(e);
      if (Math.abs(f - down) > 1) setSelection(Math.min(down, f), Math.max(down, f));
      return;
    }
    const bar = barAt(e);
    tip.hidden = !bar;
    if (bar) {
      const fps = page.poses.fps;
      tip.textContent = `${bar.label}: ${bmsdb.seconds(bar.start / fps)}–${bmsdb.seconds(bar.end / fps)}`
        + (bar.score !== undefined ? `, score ${bar.score.toFixed(2)}` : "")
        + (bar.partner_start != null ? `, partner ${bmsdb.seconds(bar.partner_start / fps)}–${bmsdb.seconds(bar.partner_end / fps)}` : "");
      tip.style.left = `${e.clientX - canvas.parentElement.getBoundingClientRect().left + 12}px`;
      tip.style.top = `${e.clientY - canvas.parentElement.getBoundingClientRect().top + 12}px`;
    }
  });
  canvas.addEventListener("pointerleave", () => { tip.hidden = true; });
  canvas.addEventListener("pointerup", (e) => {
    const f = timelineFrame(e);
    if (down !== null && Math.abs(f - down) <= 1) {
      const bar = barAt(e);
      if (bar) setSelection(bar.start, bar.end); else setFrame(f);
    }
    down = null;
  });
}

function setSelection(start, end) {
  start = Math.max(0, Math.min(page.poses.frames - 1, start));
  end = Math.max(start + 1, Math.min(page.poses.frames, end));
  page.selection = [start, end];
  $("q-start").value = start;
  $("q-end").value = end;
  const fps = page.poses.fps;
  $("q-seconds").textContent = `${bmsdb.seconds(start / fps)}–${bmsdb.seconds(end / fps)}`;
  drawTimeline();
  redrawOverlays();
}

// ---- queries ---------------------------------------------------------------------------
function initQuery() {
  $("q-start").max = page.poses.frames - 1;
  $("q-end").max = page.poses.frames;
  const fromInputs = () => {
    const s = Number($("q-start").value), e = Number($("q-end").value);
    if (Number.isFinite(s) && Number.isFinite(e) && e > s) setSelection(s, e);
  };
  $("q-start").addEventListener("change", fromInputs);
  $("q-end").addEventListener("change", fromInputs);
  $("query").addEventListener("submit", runQuery);
  $("theta").addEventListener("change", async (e) => {
    page.theta = Number(e.target.value);
    await Promise.all([loadSpectrum(page.figures.tri, spectrumUrl("triangle")),
                       loadSpectrum(page.figures.sq, spectrumUrl("square"))]);
    if (page.figures.cross.meta) showCross(page.figures.cross.meta.vs, page.crossMark);
  });
}

async function runQuery() {
  const status = $("q-status");
  if (!page.selection) { status.textContent = "Select a stretch on the timeline first (drag across it)."; return; }
  const mode = $("q-mode").value;
  const [start, end] = page.selection;
  const params = { clip: page.name, start, end, reflected: mode === "reflected" || mode === "both",
                   reversed: mode === "reversed" || mode === "both", tempo: $("q-tempo").value, top: 10 };
  status.textContent = "searching…";
  const began = performance.now();
  try {
    const data = await bmsdb.json(`/api/query/phrase${bmsdb.query(params)}`);
    window.bmsdbStats.query.push(performance.now() - began);
    page.lastHits = data.hits;
    showHits(data);
  } catch (e) {
    status.textContent = "";
    bmsdb.showError(status, e);
  }
}

function showHits(data) {
  const q = data.query;
  const kind = [q.reflected && "reflected", q.reversed && "reversed"].filter(Boolean).join(", ") || "plain";
  $("q-status").textContent = `${data.hits.length} ${kind} hit${data.hits.length === 1 ? "" : "s"} for ${bmsdb.seconds(q.start_s)}–${bmsdb.seconds(q.end_s)}`
    + ` (${(window.bmsdbStats.query.at(-1) / 1000).toFixed(2)} s)`;
  const body = document.querySelector("#hits tbody");
  body.replaceChildren();
  data.hits.forEach((h, k) => {
    const where = bmsdb.clipPage(h.clip, [h.start, h.end]);
    body.append(bmsdb.el("tr", { class: "hit", dataset: { clip: h.clip, start: h.start, end: h.end } },
      bmsdb.el("td", { text: k + 1 }),
      bmsdb.el("td", {}, bmsdb.el("a", { href: where, class: "hit-link", text: h.clip + (h.clip === page.name ? " (here)" : "") })),
      bmsdb.el("td", { text: `${h.start_s.toFixed(2)}–${h.end_s.toFixed(2)} s` + (h.tempo !== 1 ? ` ×${h.tempo.toFixed(2)}` : "") }),
      bmsdb.el("td", { class: "num", text: h.score.toFixed(4) }),
      bmsdb.el("td", { class: "num", text: `${h.distance_deg.toFixed(1)}°`,
        title: `confidence ${Math.round(100 * (h.confidence || 0))}%: how far under a typical place of the archive` }),
      bmsdb.el("td", {}, bmsdb.el("button", { type: "button", class: "cross-button", text: "cross",
        title: "cross-spectrum of this clip against the hit's clip",
        onclick: () => showCross(h.clip, [q.start, h.start]) }))));
  });
}

async function showCross(other, mark) {
  const box = $("cross-box");
  const fig = page.figures.cross;
  box.hidden = false;
  $("cross-title").textContent = `Cross-spectrum: ${page.name} × ${other}`;
  try {
    await otherPoses(other);
    await loadSpectrum(fig, `/api/cross.png${bmsdb.query({ a: page.name, b: other, theta_max: page.theta })}`);
    page.crossMark = mark;
    if (mark) { page.pair = { fig, i: mark[0], j: mark[1] }; showPair(fig, mark[0], mark[1]); }
    box.dataset.loaded = other;
  } catch (e) {
    bmsdb.showError($("cross-title"), e);
  }
}

// #sel=START-END: a hit's place, opened from another page
function applyHash() {
  const m = /sel=(\d+)-(\d+)/.exec(location.hash);
  if (!m || !page.poses) return;
  setSelection(Number(m[1]), Number(m[2]));
  setFrame(Number(m[1]));
}
window.addEventListener("hashchange", applyHash);

load();
