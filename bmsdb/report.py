"""The symmetry report as one self-contained HTML page (no network: the spectrum
is an inline PNG data URI, the bars and curves inline SVG), laid out to print on
:data:`REPORT_PAGES` A4 pages (``@media print``, a page break before each section
after the first). Pure: a clip and its :class:`~bmsdb.symmetry.Symmetry` in, text out.
"""
from __future__ import annotations

import base64
import html
import io
import os

from PIL import ImageDraw

from .picture import clip_picture
from .symmetry import AFFECTED_BELOW, Symmetry

#: Pages the report prints on when it has a gait (summary and bars; spectrum;
#: curves and classic indices); one page without.
REPORT_PAGES = 3
#: The bars' colour (a test looks for its pixels in a screenshot).
BAR_COLOUR = "#1f6fb4"
LEFT_COLOUR, RIGHT_COLOUR = "#1f6fb4", "#e0731b"
#: Frames per side of the spectrum picture at most (block means beyond): a
#: stride is still 30 pixels or more on a 10 s walk, and the page stays under a second.
SPECTRUM_SIDE = 300
_BAND_COLOUR = (255, 220, 0)
_STRIDE_COLOUR = (255, 255, 255)

_STYLE = """
body { font: 14px/1.4 system-ui, sans-serif; color: #222; margin: 24px auto; max-width: 820px; }
h1 { font-size: 22px; margin: 0 0 4px; } h2 { font-size: 17px; margin: 18px 0 6px; }
.muted { color: #666; } table { border-collapse: collapse; margin: 6px 0; }
td, th { border-bottom: 1px solid #ddd; padding: 2px 10px; text-align: right; }
th:first-child, td:first-child { text-align: left; }
.summary { background: #f4f7fb; border-left: 4px solid #1f6fb4; padding: 8px 14px; }
img { max-width: 100%; } svg { display: block; }
.curves { display: flex; flex-wrap: wrap; gap: 6px; }
@page { size: A4; margin: 14mm; }
@media print {
  body { margin: 0; max-width: none; }
  section { break-inside: avoid; }
  section.page { break-before: page; }
  img.spectrum { max-height: 200mm; }
}
"""


def _esc(x) -> str:
    return html.escape(str(x))


def _fmt(x, digits: int = 2) -> str:
    return "–" if x is None else f"{x:.{digits}f}"


def spectrum_png(clip, result: Symmetry) -> bytes:
    """The triangle spectrum of the paper's joints with Z*'s band (yellow) and
    the stride (white) marked as lines of constant lag."""
    picture = clip_picture(clip, view="triangle", max_side=SPECTRUM_SIDE)
    meta = picture.metadata
    x0, _, x1, y1 = picture.box
    per_pixel = meta["scale"] / meta["block"]
    image = picture.image.copy()
    draw = ImageDraw.Draw(image)
    for lag, colour, label in ((result.band, _BAND_COLOUR, "Z* band"),
                               (result.stride, _STRIDE_COLOUR, "stride")):
        if lag is None:
            continue
        half = lag * result.step / 2 * per_pixel    # lag L sits L/2 above the axis
        if x0 + half >= x1 - half:
            continue
        draw.line([(x0 + half, y1 - half), (x1 - half, y1 - half)], fill=colour, width=2)
        draw.text((x1 - half + 4, y1 - half - 7), label, fill=(40, 40, 40))
    buf = io.BytesIO()
    image.save(buf, format="PNG", compress_level=1)   # 4× faster than the default
    return buf.getvalue()


def bars_svg(parts: list[dict]) -> str:
    """One horizontal bar per part (symmetry 0..1) with its 95 % interval as a
    whisker and the part's threshold as a grey tick."""
    row, left, width = 30, 70, 560
    height = row * len(parts) + 30
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{left + width + 60}" '
           f'height="{height}" role="img" aria-label="symmetry per part">']
    for k in range(0, 11, 2):
        x = left + width * k / 10
        out.append(f'<line x1="{x}" y1="0" x2="{x}" y2="{height - 20}" stroke="#eee"/>'
                   f'<text x="{x}" y="{height - 6}" font-size="11" text-anchor="middle">'
                   f'{k / 10:.1f}</text>')
    for i, p in enumerate(parts):
        y = i * row + 6
        w = width * max(0.0, p["symmetry"])
        lo, hi = (left + width * v for v in p["ci"])
        out.append(f'<text x="{left - 6}" y="{y + 14}" font-size="13" text-anchor="end">'
                   f'{_esc(p["part"])}</text>'
                   f'<rect class="bar" x="{left}" y="{y}" width="{w:.1f}" height="18" '
                   f'fill="{BAR_COLOUR}"/>'
                   f'<line x1="{lo:.1f}" y1="{y + 9}" x2="{hi:.1f}" y2="{y + 9}" '
                   f'stroke="#111" stroke-width="1.5"/>'
                   f'<line x1="{lo:.1f}" y1="{y + 4}" x2="{lo:.1f}" y2="{y + 14}" stroke="#111"/>'
                   f'<line x1="{hi:.1f}" y1="{y + 4}" x2="{hi:.1f}" y2="{y + 14}" stroke="#111"/>'
                   f'<text x="{left + width + 6}" y="{y + 14}" font-size="12">'
                   f'{p["symmetry"]:.2f}</text>')
        if p["part"] in AFFECTED_BELOW:
            t = left + width * AFFECTED_BELOW[p["part"]]
            out.append(f'<line x1="{t:.1f}" y1="{y - 2}" x2="{t:.1f}" y2="{y + 20}" '
                       f'stroke="#999" stroke-width="2" stroke-dasharray="3,2"/>')
    out.append("</svg>")
    return "".join(out)


def curve_svg(name: str, left, right) -> str:
    """Left and right (half a stride on) angle curves over one normalised cycle."""
    w, h, pad = 250, 150, 28
    lo = float(min(left.min(), right.min()))
    hi = float(max(left.max(), right.max()))
    span = max(hi - lo, 1e-6)

    def path(values):
        n = len(values) - 1
        return " ".join(f"{'M' if k == 0 else 'L'}{pad + (w - pad - 6) * k / n:.1f},"
                        f"{h - pad - (h - pad - 14) * (v - lo) / span:.1f}"
                        for k, v in enumerate(values))
    return (f'<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" '
            f'aria-label="{_esc(name)} angle">'
            f'<text x="{pad}" y="11" font-size="12">{_esc(name)} (°)</text>'
            f'<rect x="{pad}" y="14" width="{w - pad - 6}" height="{h - pad - 14}" '
            f'fill="none" stroke="#ccc"/>'
            f'<text x="{pad - 3}" y="20" font-size="10" text-anchor="end">{hi:.0f}</text>'
            f'<text x="{pad - 3}" y="{h - pad}" font-size="10" text-anchor="end">{lo:.0f}</text>'
            f'<text x="{pad}" y="{h - pad + 13}" font-size="10">0</text>'
            f'<text x="{w - 6}" y="{h - pad + 13}" font-size="10" text-anchor="end">100 %</text>'
            f'<path d="{path(left)}" fill="none" stroke="{LEFT_COLOUR}" stroke-width="2"/>'
            f'<path d="{path(right)}" fill="none" stroke="{RIGHT_COLOUR}" stroke-width="2" '
            f'stroke-dasharray="5,3"/></svg>')


def _classic_html(classic: dict) -> str:
    rows = "".join(f"<tr><td>{_esc(name)}</td><td>{_fmt(r['left_deg'], 1)}</td>"
                   f"<td>{_fmt(r['right_deg'], 1)}</td><td>{_fmt(r['si'], 1)}</td></tr>"
                   for name, r in classic["rom"].items())
    st = classic["step_time_s"]
    pci = classic["pci"]
    pci_text = ("not enough strides with heel strikes on both sides" if pci is None else
                f"{pci['pci']:.1f} % (φ = {pci['phi_deg']:.1f}°, φ_ABS = "
                f"{pci['phi_abs_deg']:.1f}°, φ_CV = {pci['phi_cv']:.1f} %, "
                f"{pci['strides']} strides)")
    return (f"<table><tr><th>range of motion</th><th>left (°)</th><th>right (°)</th>"
            f"<th>Robinson SI (%)</th></tr>{rows}"
            f"<tr><td>step time</td><td>{_fmt(st['left'], 3)} s</td>"
            f"<td>{_fmt(st['right'], 3)} s</td><td>{_fmt(classic['step_time_si'], 1)}</td></tr>"
            f"</table><p>Phase coordination index (Plotnik): {_esc(pci_text)}.</p>"
            "<p class='muted'>Robinson SI = 100·(R − L)/(½(R + L)): 0 is symmetric, positive "
            "means the right is larger. PCI: 0 is perfect left–right coordination; healthy "
            "adults are reported at about 2–4 %.</p>")


def symmetry_html(clip, result: Symmetry) -> str:
    """The report page of a clip's symmetry figures (module docstring)."""
    summary = "".join(f"<p>{_esc(s)}</p>" for s in result.summary())
    head = (f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
            f"<title>Symmetry: {_esc(clip.name)}</title><style>{_STYLE}</style></head><body>"
            f"<section><h1>Symmetry of {_esc(clip.name)}</h1>"
            f"<p class='muted'>{clip.frames} frames at {clip.fps:g} fps "
            f"({clip.duration:.1f} s), {_esc(clip.source_format)} rig "
            f"{_esc(clip.skeleton.name)}.</p><div class='summary'>{summary}</div>")
    if not result.gait:
        return head + "</section></body></html>"
    rows = "".join(f"<tr><td>{_esc(p['part'])}</td><td>{p['symmetry']:.2f}</td>"
                   f"<td>{p['ci'][0]:.2f}–{p['ci'][1]:.2f}</td><td>{p['strength']:.2f}</td>"
                   f"<td>{p['phase']:.3f}</td></tr>" for p in result.parts)
    png = base64.b64encode(spectrum_png(clip, result)).decode("ascii")
    curves = "".join(curve_svg(name, c["left"], c["right_shifted"])
                     for name, c in result.curves.items())
    return (head +
            "<h2>Symmetry per body part</h2>"
            f"{bars_svg(result.parts)}"
            "<p class='muted'>Bars: the symmetry index (1 perfectly symmetric) with its 95 % "
            "interval over the clip's cycles (block bootstrap); dashed ticks: the lowest "
            "value taken as healthy. Strength: how closely the pose mirrored half a stride "
            "later matches; phase: where that mirrored match sits as a fraction of the stride "
            "(0.5 symmetric).</p>"
            "<table><tr><th>part</th><th>symmetry</th><th>95 % CI</th><th>strength</th>"
            f"<th>phase</th></tr>{rows}</table></section>"
            "<section class='page'><h2>Bilateral motion spectrum</h2>"
            f"<img class='spectrum' alt='triangle spectrum' src='data:image/png;base64,{png}'>"
            "<p class='muted'>Z red (a pose like another), Z* cyan (a pose like the mirror of "
            "another); time runs left to right, lag upwards. Yellow line: the Z* band at "
            f"{result.band * result.step / clip.fps:.2f} s; white line: the stride, "
            f"{result.stride_s:.2f} s.</p></section>"
            "<section class='page'><h2>Left and right over a normalised cycle</h2>"
            f"<div class='curves'>{curves}</div>"
            f"<p class='muted'><span style='color:{LEFT_COLOUR}'>solid: left</span>, "
            f"<span style='color:{RIGHT_COLOUR}'>dashed: right, half a stride later</span>; "
            "on a symmetric gait they coincide. Cycle from the first left heel strike.</p>"
            f"<h2>Classic gait-lab indices</h2>{_classic_html(result.classic)}</section>"
            "</body></html>")


def write_report(path, text: str) -> None:
    """Write a report page (to a temporary name, then renamed into place, so a
    failed write leaves nothing half-written)."""
    path = os.fspath(path)
    tmp = f"{path}.tmp{os.getpid()}"
    try:
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
