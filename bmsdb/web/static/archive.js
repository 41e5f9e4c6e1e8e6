// The archive page: clips with metadata, duration and motif labels, a page at a
// time; filters by motif and metadata and a search over names and descriptions.
// The server filters, counts and pages (GET /api/clips?limit=&offset=); the
// page asks for the next page as the list's end scrolls into view.
"use strict";

const PAGE = 100;

const archive = {
  keys: {},
  timer: null,
  poll: null,
  seq: 0,          // the filter generation: answers of an older one are dropped
  next: 0,         // offset of the next page, null at the end
  loading: false,
  shown: 0,
  count: 0,
  total: 0,
};

function filterParams() {
  const key = document.getElementById("meta-key").value;
  const value = document.getElementById("meta-value").value;
  return {
    q: document.getElementById("q").value.trim(),
    motif: document.getElementById("motif").value,
    where: key && value !== "" ? [`${key}=${value}`] : [],
  };
}

// The filters changed (or motif labels may have arrived): the list anew from its first page.
function refresh() {
  archive.seq++;
  archive.next = 0;
  archive.loading = false;
  return loadPage(true);
}

async function loadPage(fresh) {
  if (archive.loading || archive.next === null) return;
  const seq = archive.seq;
  const offset = archive.next;
  archive.loading = true;
  const error = document.getElementById("error");
  try {
    const [data] = await Promise.all([
      bmsdb.json("/api/clips" + bmsdb.query({ ...filterParams(), limit: PAGE, offset })),
      bmsdb.loadMotifs()]);
    if (seq !== archive.seq) return;  // the filters changed meanwhile
    error.hidden = true;
    fillChoices(data);
    render(data, fresh);
    archive.next = data.next_offset;
    clearTimeout(archive.poll);
    if (data.pending > 0) archive.poll = setTimeout(refresh, 2000);
  } catch (e) {
    if (seq === archive.seq) bmsdb.showError(error, e);
  } finally {
    if (seq === archive.seq) archive.loading = false;
  }
  if (seq === archive.seq && archive.next !== null && endInView()) loadPage(false);
}

function endInView() {
  const end = document.getElementById("list-end").getBoundingClientRect();
  return end.top < window.innerHeight + 400;
}

function fillChoices(data) {
  const motif = document.getElementById("motif");
  if (motif.options.length === 1) {
    for (const m of data.motifs) {
      motif.append(bmsdb.el("option", { value: m, text: bmsdb.motifLabel(m), title: bmsdb.MOTIF_HELP[m] || "" }));
    }
  }
  archive.keys = data.metadata_keys;
  const key = document.getElementById("meta-key");
  if (key.options.length === 1) {
    for (const k of Object.keys(data.metadata_keys)) key.append(bmsdb.el("option", { value: k, text: k }));
  }
}

function fillValues() {
  const key = document.getElementById("meta-key").value;
  const select = document.getElementById("meta-value");
  select.replaceChildren(bmsdb.el("option", { value: "", text: "any value" }));
  for (const v of archive.keys[key] || []) select.append(bmsdb.el("option", { value: v, text: v }));
  select.disabled = !key;
}

function motifChips(clip) {
  if (clip.motifs_pending) return bmsdb.el("span", { class: "pending", text: "analysing…" });
  if (clip.motifs === null) return bmsdb.el("span", { class: "none", text: "not analysed yet" });
  if (!clip.motifs.length) return bmsdb.el("span", { class: "none", text: "none found" });
  const box = bmsdb.el("span", { class: "chips" });
  for (const m of clip.motifs) {
    box.append(bmsdb.el("span", {
      class: "chip", style: `--c: ${bmsdb.MOTIF_COLOURS[m.motif] || "#555"}`,
      title: `${m.count} × ${bmsdb.motifLabel(m.motif)}, best score ${m.best_score.toFixed(2)}: `
        + (bmsdb.MOTIF_HELP[m.motif] || ""),
      text: bmsdb.motifLabel(m.motif),
    }));
  }
  return box;
}

function row(clip) {
  const meta = clip.metadata || {};
  return bmsdb.el("tr", { dataset: { clip: clip.name } },
    bmsdb.el("td", {}, bmsdb.el("a", { class: "clip-link", href: bmsdb.clipPage(clip.name), text: clip.name })),
    bmsdb.el("td", { text: meta.description || "" }),
    bmsdb.el("td", { text: [clip.subject, meta.subject_description].filter(Boolean).join(" · ") }),
    bmsdb.el("td", { class: "num", text: clip.fps }),
    bmsdb.el("td", { class: "num", text: clip.frames.toLocaleString("en") }),
    bmsdb.el("td", { class: "num", text: bmsdb.seconds(clip.duration_s, 1) }),
    bmsdb.el("td", {}, motifChips(clip)));
}

function render(data, fresh) {
  const body = document.querySelector("#clips tbody");
  const rows = data.clips.map(row);
  if (fresh) body.replaceChildren(...rows); else body.append(...rows);
  archive.shown = body.children.length;
  archive.count = data.count;
  archive.total = data.total;
  const pending = data.pending ? ` · ${data.pending} still being analysed for motifs` : "";
  const more = archive.shown < data.count ? ` (${archive.shown} shown; scroll for more)` : "";
  document.getElementById("status").textContent = `${data.count} of ${data.total} clips${more}${pending}`;
  document.body.dataset.shown = String(archive.shown);
}

function later() {
  clearTimeout(archive.timer);
  archive.timer = setTimeout(refresh, 150);
}

new IntersectionObserver((entries) => {
  if (entries.some((e) => e.isIntersecting)) loadPage(false);
}, { rootMargin: "400px" }).observe(document.getElementById("list-end"));

document.getElementById("q").addEventListener("input", later);
document.getElementById("motif").addEventListener("change", refresh);
document.getElementById("meta-key").addEventListener("change", () => { fillValues(); refresh(); });
document.getElementById("meta-value").addEventListener("change", refresh);
document.getElementById("clear").addEventListener("click", () => {
  document.getElementById("filters").reset();
  fillValues();
  refresh();
});
refresh().then(() => { document.body.dataset.ready = "1"; });
