// The archive page: clips with metadata, duration and motif labels; filters
// by motif and metadata and a search over names and descriptions, all asked of
// GET /api/clips.
"use strict";

const archive = {
  keys: {},
  timer: null,
  poll: null,
  seq: 0,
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

async function refresh() {
  const seq = ++archive.seq;
  const error = document.getElementById("error");
  try {
    const [data] = await Promise.all([bmsdb.json("/api/clips" + bmsdb.query(filterParams())),
                                      bmsdb.loadMotifs()]);
    if (seq !== archive.seq) return;  // a newer request is on its way
    error.hidden = true;
    fillChoices(data);
    render(data);
    clearTimeout(archive.poll);
    if (data.pending > 0) archive.poll = setTimeout(refresh, 2000);
  } catch (e) {
    bmsdb.showError(error, e);
  }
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

function render(data) {
  const body = document.querySelector("#clips tbody");
  body.replaceChildren();
  for (const clip of data.clips) {
    const meta = clip.metadata || {};
    body.append(bmsdb.el("tr", { dataset: { clip: clip.name } },
      bmsdb.el("td", {}, bmsdb.el("a", { class: "clip-link", href: bmsdb.clipPage(clip.name), text: clip.name })),
      bmsdb.el("td", { text: meta.description || "" }),
      bmsdb.el("td", { text: [clip.subject, meta.subject_description].filter(Boolean).join(" · ") }),
      bmsdb.el("td", { class: "num", text: clip.fps }),
      bmsdb.el("td", { class: "num", text: clip.frames.toLocaleString("en") }),
      bmsdb.el("td", { class: "num", text: bmsdb.seconds(clip.duration_s, 1) }),
      bmsdb.el("td", {}, motifChips(clip))));
  }
  const pending = data.pending ? ` · ${data.pending} still being analysed for motifs` : "";
  document.getElementById("status").textContent =
    `${data.count} of ${data.total} clips${pending}`;
}

function later() {
  clearTimeout(archive.timer);
  archive.timer = setTimeout(refresh, 150);
}

document.getElementById("q").addEventListener("input", later);
document.getElementById("motif").addEventListener("change", refresh);
document.getElementById("meta-key").addEventListener("change", () => { fillValues(); refresh(); });
document.getElementById("meta-value").addEventListener("change", refresh);
document.getElementById("clear").addEventListener("click", () => {
  document.getElementById("filters").reset();
  fillValues();
  refresh();
});
refresh();
