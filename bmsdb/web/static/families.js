// The families page: the phrases `bmsdb discover` found recurring across the
// archive (GET /api/families?min_members=&relation=&clip=), filtered; one
// family (GET /api/families/{id}, or #family=ID in the address) shown as its
// members side by side, each with its interval of its clip's spectrum and a
// stick figure, all playing together under one play/pause.
"use strict";

// Poses fetched at most per member (a long one comes a sample every few frames).
const MEMBER_POSES = 2000;
// Member cards drawn at most (a family of hundreds of strides stays playable).
const MAX_CARDS = 48;

const fam = {
  seq: 0,              // the filter generation: answers of an older one are dropped
  shownSeq: 0,         // the same for the family shown
  list: [],
  current: null,       // the family document shown
  cards: [],           // one per member: {member, index, poses, camera, spectrum, canvas...}
  clips: new Map(),    // clip name -> Promise of its API document
  spectra: new Map(),  // clip name -> Promise of {img, meta} (square view)
  phase: 0,            // 0..1 through every member's interval
  period: 1,           // seconds one pass takes at 1×
  playing: false,
  speed: 1,
};
window.bmsdbFamilies = fam;   // what the browser test reads

const $ = (id) => document.getElementById(id);

// ---- the list ------------------------------------------------------------------------
function filterParams() {
  const min = $("min-members").value.trim();
  return { min_members: min, relation: $("relation").value, clip: $("clip").value.trim() };
}

async function refresh() {
  const seq = ++fam.seq;
  const error = $("error");
  try {
    const [data] = await Promise.all([bmsdb.json("/api/families" + bmsdb.query(filterParams())),
                                      bmsdb.loadRelations()]);
    if (seq !== fam.seq) return;
    error.hidden = true;
    fillRelations();
    showRun(data.run);
    fam.list = data.families;
    const rows = data.families.map(row);
    document.querySelector("#families tbody").replaceChildren(...rows);
    $("status").textContent = data.run === null ? ""
      : `${data.count} famil${data.count === 1 ? "y" : "ies"}` + (filtered() ? " match the filters" : "");
    markShown();
    document.body.dataset.listed = String(seq);
  } catch (e) {
    if (seq !== fam.seq) return;
    document.querySelector("#families tbody").replaceChildren();
    $("status").textContent = "";
    bmsdb.showError(error, e);
  }
}

function filtered() {
  const p = filterParams();
  return (p.min_members && p.min_members !== "2") || p.relation || p.clip;
}

function fillRelations() {
  const select = $("relation");
  if (select.options.length > 1) return;
  for (const r of bmsdb.RELATIONS) {
    select.append(bmsdb.el("option", { value: r, text: r, title: bmsdb.RELATION_INFO[r].help }));
  }
}

function showRun(run) {
  const box = $("run");
  if (run === null) {
    box.textContent = "Discovery has not run on this archive: bmsdb discover ARCHIVE finds its families.";
    return;
  }
  const p = run.parameters || {}, f = run.figures || {};
  const parts = [`found ${run.created_at.replace("T", " ").slice(0, 16)}`];
  if (p.relations) parts.push(`relations ${p.relations.join(", ")}`);
  if (p.tempo) parts.push(`tempo ${p.tempo[0]}–${p.tempo[1]}×`);
  if (p.min_length !== undefined) parts.push(`at least ${p.min_length} s`);
  if (p.max_deg !== undefined) parts.push(`within ${p.max_deg}°`);
  if (f.clips !== undefined) parts.push(`${f.clips} clips compared`);
  box.textContent = parts.join(" · ");
}

function relationChips(names) {
  const box = bmsdb.el("span", { class: "chips" });
  for (const r of bmsdb.RELATIONS.filter((n) => names.includes(n))) box.append(bmsdb.relationChip(r));
  return box;
}

function memberPlace(m) {
  return `${m.start_s.toFixed(2)}–${m.end_s.toFixed(2)} s`;
}

function row(f) {
  const first = f.members[0];
  return bmsdb.el("tr", { class: "family-row", dataset: { family: f.id }, onclick: (e) => {
    if (e.target.closest("a")) return;   // the clip link goes to the clip
    location.hash = `family=${f.id}`;
  } },
  bmsdb.el("td", { class: "num" }, bmsdb.el("a", { href: bmsdb.familyPage(f.id), class: "family-link", text: f.id })),
  bmsdb.el("td", { class: "num", text: f.size }),
  bmsdb.el("td", { class: "num", text: bmsdb.seconds(f.length_s, 2) }),
  bmsdb.el("td", {}, relationChips(f.relations)),
  bmsdb.el("td", {}, bmsdb.el("a", { class: "clip-link", href: bmsdb.clipPage(first.clip, [first.start, first.end]),
    text: first.clip }), ` ${memberPlace(first)}`));
}

function markShown() {
  const id = fam.current ? String(fam.current.id) : null;
  for (const tr of document.querySelectorAll("#families tbody tr")) {
    tr.classList.toggle("selected", tr.dataset.family === id);
  }
}

// ---- one family ------------------------------------------------------------------------
function clipInfo(name) {
  if (!fam.clips.has(name)) fam.clips.set(name, bmsdb.json(bmsdb.clipApi(name)));
  return fam.clips.get(name);
}

function clipSpectrum(name) {
  if (!fam.spectra.has(name)) {
    const api = bmsdb.clipApi(name);
    fam.spectra.set(name, (async () => {
      const meta = await bmsdb.json(`${api}/spectrum?view=square`);
      const img = new Image();
      img.src = `${api}/spectrum.png?view=square`;
      await img.decode();
      return { img, meta };
    })());
  }
  return fam.spectra.get(name);
}

async function showFamily(id) {
  const seq = ++fam.shownSeq;
  pause();
  const section = $("family");
  delete document.body.dataset.family;
  try {
    const [f] = await Promise.all([bmsdb.json(`/api/families/${encodeURIComponent(id)}`), bmsdb.loadRelations()]);
    if (seq !== fam.shownSeq) return;
    fam.current = f;
    markShown();
    section.hidden = false;
    $("error").hidden = true;
    $("family-title").textContent = `Family ${f.id}`;
    const shown = f.members.slice(0, MAX_CARDS);
    $("family-facts").replaceChildren(`${f.size} members`
      + (shown.length < f.size ? ` (the first ${shown.length} shown)` : "")
      + ` · ${bmsdb.seconds(f.length_s)} · `, relationChips(f.relations));
    fam.cards = shown.map((m, k) => card(m, k));
    $("members").replaceChildren(...fam.cards.map((c) => c.box));
    await Promise.all(fam.cards.map(loadCard));
    if (seq !== fam.shownSeq) return;
    fam.period = Math.max(...fam.cards.map((c) => c.seconds));
    setPhase(0);
    document.body.dataset.family = String(f.id);
  } catch (e) {
    if (seq !== fam.shownSeq) return;
    fam.current = null;
    section.hidden = true;
    markShown();
    bmsdb.showError("error", e);
  }
}

function card(m, k) {
  const figure = bmsdb.el("canvas", { class: "member-figure", width: 260, height: 280, title: "drag to turn, wheel to zoom" });
  const spectrum = bmsdb.el("canvas", { class: "member-spectrum", width: 180, height: 180,
    title: "the member's own spectrum over its interval (square view): red Z, cyan Z*" });
  const clock = bmsdb.el("p", { class: "member-clock status" });
  const relation = k === 0
    ? bmsdb.el("span", { class: "chip rel first", title: "the member the others' relations are to", text: "first" })
    : bmsdb.relationChip(m.relation);
  const box = bmsdb.el("article", { class: "member", dataset: { index: k, clip: m.clip, relation: m.relation } },
    bmsdb.el("h3", {}, `${k + 1}. `, bmsdb.el("a", { class: "clip-link", href: bmsdb.clipPage(m.clip, [m.start, m.end]), text: m.clip }),
      " ", relation),
    bmsdb.el("p", { class: "member-facts" },
      bmsdb.el("span", { title: "source frames, end exclusive", text: `frames ${m.start}–${m.end}` }),
      bmsdb.el("span", { text: memberPlace(m) }),
      bmsdb.el("span", { title: "tempo of this member against the first", text: `tempo ×${m.tempo.toFixed(2)}` }),
      bmsdb.el("span", { title: "distance to the first member (equivalent angle)", text: `${m.distance_deg.toFixed(1)}°` })),
    figure, clock, spectrum);
  return { member: m, index: k, box, figure, spectrum, clock, poses: null, picture: null,
           camera: new OrbitCamera(0.6, 0.2, 2.6), frame: 0, seconds: (m.end_s - m.start_s) || 1 };
}

async function loadCard(c) {
  const m = c.member;
  const api = bmsdb.clipApi(m.clip);
  const [info, answer] = await Promise.all([clipInfo(m.clip),
    bmsdb.bytes(`${api}/poses${bmsdb.query({ format: "f32", start: m.start, end: m.end, max: MEMBER_POSES })}`)]);
  const step = Number(answer.headers.get("X-Bmsdb-Step")) || 1;
  const skeleton = new Skeleton(info.skeleton_bones, info.parents, info.bone_twins);
  c.poses = new Poses(m.clip, info.fps, skeleton, new Float32Array(answer.data), m.end - m.start, step);
  c.seconds = c.poses.frames / info.fps;
  c.camera.yaw = c.poses.heading(0) + 0.6;   // face the subject at the interval's start
  c.camera.attach(c.figure, () => drawCard(c));
  try {
    c.picture = await clipSpectrum(m.clip);
  } catch (e) {
    c.picture = null;   // the figure still plays; say why the picture is missing
    c.spectrum.replaceWith(bmsdb.el("p", { class: "status error", text: `spectrum: ${e.message}` }));
  }
  c.box.dataset.loaded = "1";
}

// ---- playing together -------------------------------------------------------------------
// The frame of a member's interval (0-based) at a phase of the whole pass.
function frameAt(c, phase) {
  const n = c.poses.frames;
  const t = Math.min(n - 1, Math.floor(phase * n));
  const info = bmsdb.RELATION_INFO[c.member.relation] || {};
  return $("align-reversed").checked && info.reversed ? n - 1 - t : t;
}

function setPhase(u) {
  fam.phase = Math.max(0, Math.min(1, u));
  $("scrub").value = String(Math.round(fam.phase * 1000));
  for (const c of fam.cards) if (c.poses) drawCard(c);
  $("family-clock").textContent = `${bmsdb.seconds(fam.phase * fam.period)} of ${bmsdb.seconds(fam.period)} at 1×`;
}

function drawCard(c) {
  c.frame = frameAt(c, fam.phase);
  const pose = c.poses.frame(c.frame);
  c.camera.target = [pose[0], 0.9, pose[2]];
  drawFigure(c.figure, pose, c.poses.skeleton, c.camera, { groundSize: 3 });
  const source = c.member.start + c.frame;
  c.clock.textContent = `${bmsdb.seconds(source / c.poses.fps)} · frame ${source}`;
  c.box.dataset.frame = String(source);
  drawSpectrum(c);
}

// The square view of the member's clip, cut to [start, end) × [start, end),
// with a ring at the moment shown (on the diagonal: the moment against itself).
function drawSpectrum(c) {
  if (!c.picture) return;
  const { img, meta } = c.picture;
  const canvas = c.spectrum;
  const ctx = canvas.getContext("2d");
  const perFrame = meta.scale / meta.block;   // picture pixels per frame
  const [x0, y0] = meta.box;
  const m = c.member;
  const side = Math.max(1, (m.end - m.start) * perFrame);
  ctx.imageSmoothingEnabled = false;
  ctx.fillStyle = "#000";
  ctx.fillRect(0, 0, canvas.width, canvas.height);
  ctx.drawImage(img, x0 + m.start * perFrame, y0 + m.start * perFrame, side, side, 0, 0, canvas.width, canvas.height);
  const at = ((c.frame + 0.5) / (m.end - m.start)) * canvas.width;
  ctx.strokeStyle = "rgba(255, 215, 0, 0.95)";
  ctx.lineWidth = 2;
  ctx.beginPath(); ctx.arc(at, at, 6, 0, 2 * Math.PI); ctx.stroke();
}

function play() {
  if (!fam.cards.length || fam.cards.some((c) => !c.poses)) return;
  fam.playing = true;
  $("play").textContent = "Pause";
  let last = performance.now();
  if (fam.phase >= 1) fam.phase = 0;
  const tick = (now) => {
    if (!fam.playing) return;
    let u = fam.phase + ((now - last) / 1000) * fam.speed / fam.period;
    last = now;
    if (u >= 1) u = 0;   // all finished together: again from the start
    setPhase(u);
    requestAnimationFrame(tick);
  };
  requestAnimationFrame(tick);
}

function pause() {
  fam.playing = false;
  $("play").textContent = "Play";
}

// ---- wiring --------------------------------------------------------------------------------
function applyHash() {
  const m = /family=(\d+)/.exec(location.hash);
  if (m) showFamily(m[1]);
}

$("play").addEventListener("click", () => (fam.playing ? pause() : play()));
$("scrub").addEventListener("input", (e) => { pause(); setPhase(Number(e.target.value) / 1000); });
$("speed").addEventListener("change", (e) => { fam.speed = Number(e.target.value); });
$("align-reversed").addEventListener("change", () => setPhase(fam.phase));
document.addEventListener("keydown", (e) => {
  if (e.target.closest("input, select, textarea") || !fam.cards.length) return;
  if (e.key === " ") { e.preventDefault(); fam.playing ? pause() : play(); }
});
$("min-members").addEventListener("change", refresh);
$("relation").addEventListener("change", refresh);
$("clip").addEventListener("change", refresh);
$("clip").addEventListener("search", refresh);
$("clear").addEventListener("click", () => { $("filters").reset(); refresh(); });
window.addEventListener("hashchange", applyHash);

// ?clip=NAME in the address: the list of that clip's families
const initial = new URLSearchParams(location.search);
if (initial.get("clip")) $("clip").value = initial.get("clip");
refresh().then(() => { document.body.dataset.ready = "1"; });
applyHash();
