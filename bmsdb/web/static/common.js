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

  showError(where, error) {
    const box = typeof where === "string" ? document.getElementById(where) : where;
    if (!box) return;
    box.textContent = error instanceof ApiError
      ? `${error.message} (HTTP ${error.status})` : String(error.message || error);
    box.hidden = false;
  },
};
