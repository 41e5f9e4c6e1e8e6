// Shared helpers of the bmsdb pages: API calls, formatting, the motif table.
"use strict";

class ApiError extends Error {
  constructor(status, body) {
    super((body && body.message) || `HTTP ${status}`);
    this.status = status;
    this.body = body;
  }
}

const bmsdb = {
  // GET a JSON endpoint; a 4xx/5xx becomes an ApiError carrying the server's message.
  async json(url, options) {
    const response = await fetch(url, options);
    let body = null;
    try { body = await response.json(); } catch (e) { body = null; }
    if (!response.ok) throw new ApiError(response.status, body);
    return body;
  },

  // GET binary data: {data: ArrayBuffer, headers}.
  async bytes(url) {
    const response = await fetch(url);
    if (!response.ok) {
      let body = null;
      try { body = await response.json(); } catch (e) { body = null; }
      throw new ApiError(response.status, body);
    }
    return { data: await response.arrayBuffer(), headers: response.headers };
  },

  query(params) {
    const q = new URLSearchParams();
    for (const [k, v] of Object.entries(params)) {
      if (v === undefined || v === null || v === "") continue;
      if (Array.isArray(v)) v.forEach((x) => q.append(k, x)); else q.append(k, v);
    }
    const s = q.toString();
    return s ? `?${s}` : "";
  },

  clipApi(name) { return `/api/clips/${encodeURIComponent(name)}`; },

  clipPage(name, sel) {
    return `/clip/${encodeURIComponent(name)}` + (sel ? `#sel=${sel[0]}-${sel[1]}` : "");
  },

  seconds(s, digits = 2) { return `${Number(s).toFixed(digits)} s`; },

  el(tag, attrs = {}, ...children) {
    const node = document.createElement(tag);
    for (const [k, v] of Object.entries(attrs)) {
      if (v === undefined || v === null || v === false) continue;
      if (k === "class") node.className = v;
      else if (k === "text") node.textContent = v;
      else if (k.startsWith("on")) node.addEventListener(k.slice(2), v);
      else if (k === "dataset") Object.assign(node.dataset, v);
      else node.setAttribute(k, v === true ? "" : v);
    }
    for (const c of children) {
      if (c === null || c === undefined) continue;
      node.append(c instanceof Node ? c : document.createTextNode(String(c)));
    }
    return node;
  },

  // One colour per motif (DESIGN.md §4), the same on every page.
  // The motif table, as the server's /api/motifs serves it (one table in the
  // library for pictures, pages and CLI help): names in order, colours, help.
  MOTIFS: [],
  MOTIF_COLOURS: {},
  MOTIF_HELP: {},
  loadMotifs() {
    if (!this.motifTable) {
      this.motifTable = this.json("/api/motifs").then((table) => {
        for (const m of table.motifs) {
          this.MOTIFS.push(m.name);
          this.MOTIF_COLOURS[m.name] = m.colour;
          this.MOTIF_HELP[m.name] = m.help;
        }
        return table.motifs;
      });
    }
    return this.motifTable;
  },

  motifLabel(m) { return m.replace(/_/g, " "); },

  // The relations of a family member to the family's first member, as the
  // server's /api/relations serves them (bmsdb.recurrence's table): names in
  // order, whether each is mirrored and/or reversed, help.
  RELATIONS: [],
  RELATION_INFO: {},
  loadRelations() {
    if (!this.relationTable) {
      this.relationTable = this.json("/api/relations").then((table) => {
        for (const r of table.relations) {
          this.RELATIONS.push(r.name);
          this.RELATION_INFO[r.name] = r;
        }
        return table.relations;
      });
    }
    return this.relationTable;
  },

  // A relation as a chip: drawn red when the same side leads (as Z), cyan when
  // mirrored (as Z*), outlined when reversed; its help as the tooltip.
  relationChip(name) {
    const r = this.RELATION_INFO[name] || {};
    return this.el("span", {
      class: ["chip", "rel", r.mirrored ? "mirrored" : "same-side", r.reversed ? "reversed" : ""].join(" ").trim(),
      title: r.help || "", dataset: { relation: name }, text: name,
    });
  },

  familyPage(id) { return `/families#family=${encodeURIComponent(id)}`; },

  // The pages of the main navigation, put in each page's header from here (one
  // list for every page): path, label.
  PAGES: [["/", "Archive"], ["/families", "Families"]],
  navigation() {
    const header = document.querySelector("body > header");
    if (!header || header.querySelector("nav.nav")) return;
    const here = location.pathname;
    const nav = this.el("nav", { class: "nav", "aria-label": "pages" });
    for (const [path, label] of this.PAGES) {
      const current = path === "/" ? here === "/" : here === path || here.startsWith(`${path}/`);
      nav.append(this.el("a", { href: path, text: label, "aria-current": current ? "page" : null }));
    }
    header.append(nav);
  },

  showError(where, error) {
    const box = typeof where === "string" ? document.getElementById(where) : where;
    if (!box) return;
    box.textContent = error instanceof ApiError
      ? `${error.message} (HTTP ${error.status})` : String(error.message || error);
    box.hidden = false;
  },
};

bmsdb.navigation();
