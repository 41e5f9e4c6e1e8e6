"""Pictures of bilateral motion spectra (paper §3–4.3) as PNG images.

Colours: R = Z, G = B = Z* — Z red, Z* cyan, both bright together white
(repetition and symmetry at once). Spectrum values live near 1 (Z ∈ [0.95, 1]
on a walk), so each value goes through a stated contrast map, linear in the
equivalent angle (DESIGN.md §3):

    brightness = clip(1 − θ / θ_max, 0, 1),   θ = θ(1 − Z) in degrees

(paper metric θ = 2·arccos(Z), chordal θ = 2·arcsin(√(1 − Z))): identical
states are full brightness, θ_max (default 30°) and beyond are black. The map
is drawn as a legend in degrees on the image and recorded in the PNG's text
metadata (key ``bmsdb``, JSON; and ``Description``).

Views: ``square`` (row i = time of A going down, column j = time of B going
right) and ``triangle`` (the upper triangle turned 45°: the identity axis runs
left to right as time, in seconds under it, lag grows upwards).

Long clips: each pixel is the mean of a block of ``block × block`` frame pairs,
``block = ceil(max(Na, Nb) / max_side)``, computed tile by tile
(:func:`bmsdb.spectra.block_mean_spectra`), so no N×N array is ever held.

Memory bound of :func:`clip_picture` / :func:`states_picture` (numpy allocations,
beyond the clip's own arrays), with P = max_side and T = tile:

    16·P² (block sums of Z and Z*, float64)  +  8·T² (one float32 tile of each)
    +  ~1 KB·T (row sums)  +  per frame 80·J bytes (paper) or 160·J (chordal)
    for the states, their mirror and transposes or embeddings

With the defaults (P = T = 1024) that is under **40 MB + 200·J bytes per frame**
(J = 15: 3 KB per frame): measured 34 MB (paper) and 47 MB (chordal) for 12,000
frames, against 576 MB for one float32 12,000² array. Drawing adds ~11 MB (the
canvas and the contrast map, computed in chunks). Time stays O(N²): ~1 s per
10,000² frame pairs on two cores.
"""
from __future__ import annotations

import io
import json
import math
import os
from dataclasses import dataclass, field

import numpy as np
from PIL import Image, ImageDraw, ImageFont
from PIL.PngImagePlugin import PngInfo

from .errors import ParameterError
from .motifs import MOTIF_TABLE
from .spectra import (DEFAULT_TILE, SpectrumTile, block_mean_spectra, block_means,
                      clip_states, equivalent_angle)
from .spectra.metrics import check_metric

#: Default contrast: 0° is full brightness, this angle (degrees) and beyond black.
DEFAULT_THETA_MAX = 30.0
#: Spectra larger than this (frames per side) are decimated by block means.
MAX_SIDE = 1024
#: Spectra smaller than this (pixels per side) are enlarged by a whole factor.
MIN_SIDE = 480
VIEWS = ("square", "triangle")

_BACKGROUND = (255, 255, 255)
_INK = (0, 0, 0)
_MARGIN_LEFT, _MARGIN_RIGHT, _MARGIN_TOP = 64, 24, 40
_AXIS_H, _LEGEND_H = 40, 86
_CHUNK = 1 << 16


@dataclass(frozen=True)
class ContrastMap:
    """brightness = clip(1 − θ(1 − Z)/θ_max, 0, 1), θ the metric's equivalent angle."""

    metric: str = "paper"
    theta_max: float = DEFAULT_THETA_MAX

    def __post_init__(self):
        check_metric(self.metric)
        if not (np.isfinite(self.theta_max) and 0 < self.theta_max <= 180):
            raise ParameterError(f"theta_max must be in (0°, 180°], got {self.theta_max!r}")

    def __call__(self, spectrum) -> np.ndarray:
        """Brightness in [0, 1] of spectrum values, same shape, float32."""
        z = np.asarray(spectrum)
        out = np.empty(z.shape, dtype=np.float32)
        flat_in, flat_out = z.reshape(-1), out.reshape(-1)
        for k in range(0, flat_in.size, _CHUNK):  # chunks keep float64 temporaries small
            part = slice(k, k + _CHUNK)
            theta = equivalent_angle(1.0 - flat_in[part].astype(np.float64), self.metric)
            flat_out[part] = np.clip(1.0 - theta / self.theta_max, 0.0, 1.0)
        return out

    @property
    def angle_formula(self) -> str:
        return ("theta = 2*arccos(1 - D)" if self.metric == "paper"
                else "theta = 2*arcsin(sqrt(D))")

    def describe(self) -> str:
        return (f"R = Z, G = B = Z*; brightness = clip(1 - theta/{self.theta_max:g} deg, 0, 1), "
                f"{self.angle_formula}, D = 1 - Z ({self.metric} metric)")

    def to_dict(self) -> dict:
        return {"channels": "R = Z, G = B = Z*", "map": "clip(1 - theta/theta_max, 0, 1)",
                "theta": self.angle_formula, "theta_max_deg": float(self.theta_max),
                "metric": self.metric}


@dataclass
class SpectrumPicture:
    """A rendered picture and what it shows. ``metadata`` (JSON-able) goes into the
    PNG as text key ``bmsdb``; ``box`` is the spectrum's pixel box (x0, y0, x1, y1)."""

    image: Image.Image
    metadata: dict = field(default_factory=dict)

    @property
    def box(self) -> tuple[int, int, int, int]:
        return tuple(self.metadata["box"])

    def png_bytes(self) -> bytes:
        info = PngInfo()
        info.add_text("bmsdb", json.dumps(self.metadata, sort_keys=True))
        info.add_text("Description", self.metadata.get("contrast_text", ""))
        info.add_text("Software", "bmsdb")
        buf = io.BytesIO()
        self.image.save(buf, format="PNG", pnginfo=info, optimize=False)
        return buf.getvalue()

    def save(self, path) -> None:
        """Write the PNG (to a temporary name, then renamed into place)."""
        path = os.fspath(path)
        tmp = f"{path}.tmp{os.getpid()}"
        try:
            with open(tmp, "wb") as f:
                f.write(self.png_bytes())
            os.replace(tmp, path)
        finally:
            if os.path.exists(tmp):
                os.remove(tmp)


# ---- pixels ----------------------------------------------------------------------

def bilateral_rgb(z, zs, contrast: ContrastMap) -> np.ndarray:
    """R = contrast(Z), G = B = contrast(Z*): (P, Q) ×2 -> (P, Q, 3) uint8."""
    z, zs = np.asarray(z), np.asarray(zs)
    if z.shape != zs.shape or z.ndim != 2:
        raise ParameterError(f"Z and Z* must be matching 2-D arrays, got {z.shape}, {zs.shape}")
    rgb = np.empty(z.shape + (3,), dtype=np.uint8)
    rgb[..., 0] = np.rint(contrast(z) * 255)
    rgb[..., 1] = np.rint(contrast(zs) * 255)
    rgb[..., 2] = rgb[..., 1]
    return rgb


def enlarge(rgb: np.ndarray, scale: int) -> np.ndarray:
    """Each pixel as a scale × scale square (nearest neighbour)."""
    return rgb if scale == 1 else np.repeat(np.repeat(rgb, scale, axis=0), scale, axis=1)


def triangle_pixels(rgb: np.ndarray, scale: int = 1):
    """The upper triangle (j ≥ i) of a square picture turned 45°, identity axis at
    the bottom: (P, P, 3) -> ((H, W, 3) uint8, (H, W) bool inside), W = P·scale,
    H = ceil(W / 2). Output pixel (x, y), y counted up from the axis, samples
    square pixel (i, j) = (⌊t − h⌋, ⌊t + h⌋) with t = (x + ½)/scale, h = y/scale:
    a 45° turn and a uniform 1/√2 scale, so time runs along x, lag = 2h up the
    picture, and the bottom row is the identity axis itself. t ± h is never a
    whole number, so no sample sits on a pixel edge and the triangle is symmetric."""
    p = rgb.shape[0]
    if rgb.shape[1] != p:
        raise ParameterError("the triangle view needs a square (self) spectrum")
    width = p * scale
    height = (width + 1) // 2
    t = (np.arange(width) + 0.5) / scale
    h = np.arange(height)[::-1] / scale   # row 0 is the top: the largest lag
    i = np.floor(t[None, :] - h[:, None]).astype(np.intp)
    j = np.floor(t[None, :] + h[:, None]).astype(np.intp)
    inside = (i >= 0) & (j < p)
    out = np.empty((height, width, 3), dtype=np.uint8)
    out[:] = _BACKGROUND
    out[inside] = rgb[i[inside], j[inside]]
    return out, inside


# ---- drawing ---------------------------------------------------------------------

def _font(size: int = 12):
    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # pragma: no cover - Pillow without FreeType
        return ImageFont.load_default()


def nice_step(span: float, target: int = 6) -> float:
    """A round tick step (1, 2 or 5 × 10^k) giving about ``target`` ticks over span."""
    if not (span > 0):
        return 1.0
    raw = span / target
    power = 10.0 ** math.floor(math.log10(raw))
    for m in (1.0, 2.0, 5.0, 10.0):
        if raw <= m * power:
            return m * power
    return 10.0 * power  # pragma: no cover


def _label(value: float, step: float) -> str:
    decimals = max(0, -int(math.floor(math.log10(step)))) if step < 1 else 0
    return f"{value:.{decimals}f}"


def _ticks(span: float, target: int = 6):
    step = nice_step(span, target)
    return [(k * step, _label(k * step, step)) for k in range(int(span / step + 1e-9) + 1)], step


def _draw_x_axis(draw, x0, y, width, seconds, font, caption):
    ticks, _ = _ticks(seconds)
    for value, text in ticks:
        x = x0 + (value / seconds) * width if seconds > 0 else x0
        draw.line([(x, y), (x, y + 4)], fill=_INK)
        w = draw.textlength(text, font=font)
        draw.text((x - w / 2, y + 6), text, fill=_INK, font=font)
    w = draw.textlength(caption, font=font)
    draw.text((x0 + width / 2 - w / 2, y + 21), caption, fill=_INK, font=font)


def _draw_y_axis(draw, x, y0, height, seconds, font, caption, upward=False):
    ticks, _ = _ticks(seconds, 5)
    for value, text in ticks:
        frac = value / seconds if seconds > 0 else 0.0
        y = y0 + height - frac * height if upward else y0 + frac * height
        draw.line([(x - 4, y), (x, y)], fill=_INK)
        w = draw.textlength(text, font=font)
        draw.text((x - 7 - w, y - 6), text, fill=_INK, font=font)
    draw.text((4, y0 - 16), caption, fill=_INK, font=font)


def _draw_legend(canvas, draw, x0, y0, contrast: ContrastMap, font):
    """Two bars (Z red, Z* cyan) of the contrast map over 0..θ_max, ticks in degrees."""
    bar_w, bar_h = 200, 10
    ramp = np.clip(1.0 - np.linspace(0.0, 1.0, bar_w), 0, 1)
    for row, (name, channels) in enumerate((("Z", (0,)), ("Z*", (1, 2)))):
        bar = np.zeros((bar_h, bar_w, 3), dtype=np.uint8)
        for c in channels:
            bar[..., c] = np.rint(ramp * 255)
        y = y0 + row * 34
        draw.text((x0, y - 1), name, fill=_INK, font=font)
        canvas.paste(Image.fromarray(bar), (x0 + 24, y))
        draw.rectangle([x0 + 23, y - 1, x0 + 24 + bar_w, y + bar_h], outline=_INK)
        ticks, _ = _ticks(contrast.theta_max, 3)
        for value, text in ticks:
            x = x0 + 24 + value / contrast.theta_max * (bar_w - 1)
            draw.line([(x, y + bar_h), (x, y + bar_h + 3)], fill=_INK)
            label = f"{text}°" + ("+" if value >= contrast.theta_max else "")
            w = draw.textlength(label, font=font)
            draw.text((x - w / 2, y + bar_h + 4), label, fill=_INK, font=font)
    lines = ["brightness = 1 - theta/theta_max, clipped at 0",
             f"{contrast.angle_formula}, D = 1 - Z",
             f"theta_max = {contrast.theta_max:g}°, {contrast.metric} metric",
             "red Z, cyan Z*, white both"]
    for k, line in enumerate(lines):
        draw.text((x0 + 24 + bar_w + 20, y0 - 2 + 16 * k), line, fill=_INK, font=font)


def _draw_axes(draw, view: str, box, a_seconds: float, b_seconds: float, font,
               names: tuple[str | None, str | None]):
    """Time axes in seconds: square, A down and B across; triangle, time along
    the identity axis and lag up to the apex (a lag of the whole clip)."""
    x0, y0, x1, y1 = box
    if view == "square":
        draw.rectangle([x0 - 1, y0 - 1, x1, y1], outline=_INK)
        a_name, b_name = names
        _draw_x_axis(draw, x0, y1 + 2, x1 - x0, b_seconds, font,
                     "time (s)" + (f" of {b_name}" if b_name else ""))
        _draw_y_axis(draw, x0 - 2, y0, y1 - y0, a_seconds, font,
                     "time (s)" + (f" of {a_name}" if b_name else ""))
    else:
        draw.line([(x0, y1), (x1, y1)], fill=_INK)
        _draw_x_axis(draw, x0, y1 + 2, x1 - x0, a_seconds, font, "time (s)")
        _draw_y_axis(draw, x0 - 2, y0, y1 - y0, a_seconds, font, "lag (s)", upward=True)


def render_spectra(z, zs, *, view: str = "square", fps: float = 120.0,
                   vs_fps: float | None = None, block: int = 1, frames=None,
                   contrast: ContrastMap | None = None, title: str = "",
                   info: dict | None = None) -> SpectrumPicture:
    """Draw (block-mean) spectra: (P, Q) Z and Z* -> SpectrumPicture.

    ``block``: frames per pixel (for the time axes); ``frames``: (Na, Nb) frame
    counts (default P·block, Q·block); ``fps``/``vs_fps``: frame rates of A and B.
    ``info``: extra metadata (``clip``, ``vs`` name the axes). Pure: arrays in,
    an image out.
    """
    if view not in VIEWS:
        raise ParameterError(f"unknown view {view!r}; choose one of {', '.join(VIEWS)}")
    contrast = contrast or ContrastMap()
    info = dict(info or {})
    rgb = bilateral_rgb(z, zs, contrast)
    p, q = rgb.shape[:2]
    na, nb = frames if frames is not None else (p * block, q * block)
    vs_fps = fps if vs_fps is None else vs_fps
    scale = max(1, -(-MIN_SIDE // max(p, q)))  # whole factor, at least MIN_SIDE pixels
    pixels = enlarge(rgb, scale) if view == "square" else triangle_pixels(rgb, scale)[0]
    ph, pw = pixels.shape[:2]
    width = max(_MARGIN_LEFT + pw + _MARGIN_RIGHT, _MARGIN_LEFT + 560)
    canvas = Image.new("RGB", (width, _MARGIN_TOP + ph + _AXIS_H + _LEGEND_H), _BACKGROUND)
    box = (_MARGIN_LEFT, _MARGIN_TOP, _MARGIN_LEFT + pw, _MARGIN_TOP + ph)
    canvas.paste(Image.fromarray(pixels), box[:2])
    draw = ImageDraw.Draw(canvas)
    font = _font(12)
    draw.text((_MARGIN_LEFT, 8), title, fill=_INK, font=_font(13))
    # a pixel stands for `block` frames (the last block possibly fewer)
    _draw_axes(draw, view, box, p * block / fps, q * block / vs_fps, font,
               (info.get("clip"), info.get("vs")))
    _draw_legend(canvas, draw, _MARGIN_LEFT, box[3] + _AXIS_H + 12, contrast, font)
    info.update({"view": view, "block": int(block), "scale": int(scale),
                 "pixels": [int(p), int(q)], "frames": int(na), "vs_frames": int(nb),
                 "fps": float(fps), "vs_fps": float(vs_fps), "box": list(box),
                 "contrast": contrast.to_dict(), "contrast_text": contrast.describe()})
    return SpectrumPicture(canvas, info)


# ---- from states and clips ------------------------------------------------------------

def block_for(n_frames: int, max_side: int = MAX_SIDE) -> int:
    """Frames per pixel so that n_frames fit in max_side pixels."""
    if not (isinstance(max_side, (int, np.integer)) and max_side >= 16):
        raise ParameterError(f"max_side must be a whole number of pixels ≥ 16, got {max_side!r}")
    return max(1, -(-int(n_frames) // int(max_side)))


def states_picture(qa, qb=None, *, twins, fps: float, vs_fps: float | None = None,
                   view: str = "square", metric: str = "paper", weights=None,
                   theta_max: float = DEFAULT_THETA_MAX, max_side: int = MAX_SIDE,
                   tile: int = DEFAULT_TILE, title: str = "",
                   info: dict | None = None) -> SpectrumPicture:
    """The picture of states of any length in bounded memory (module docstring):
    block means computed tile by tile in float32, then drawn."""
    if view not in VIEWS:
        raise ParameterError(f"unknown view {view!r}; choose one of {', '.join(VIEWS)}")
    if view == "triangle" and qb is not None:
        raise ParameterError("the triangle view shows one clip's spectrum; "
                             "use the square view for a cross-spectrum")
    contrast = ContrastMap(metric, theta_max)
    na = np.shape(qa)[0]
    nb = na if qb is None else np.shape(qb)[0]
    block = block_for(max(na, nb), max_side)
    z, zs = block_mean_spectra(qa, qb, twins=twins, block=block, metric=metric,
                               weights=weights, tile=tile, dtype=np.float32)
    return render_spectra(z, zs, view=view, fps=fps, vs_fps=vs_fps, block=block,
                          frames=(na, nb), contrast=contrast, title=title, info=info)


def _title(states, metric: str) -> str:
    who = states.clip_a if states.is_self else f"{states.clip_a} vs {states.clip_b}"
    joints = states.joints if isinstance(states.joints, str) else "custom"
    return (f"{who}: Z red, Z* cyan; {metric} metric, {joints} joints ({len(states.names)}), "
            f"root {states.root}")


def _info(states, metric: str) -> dict:
    return {"clip": states.clip_a, "vs": states.clip_b, "metric": metric,
            "joints": states.joints if isinstance(states.joints, str) else "custom",
            "joint_names": list(states.names), "root": states.root,
            "weights": [round(float(w), 12) for w in states.weights]}


def clip_picture(clip_a, clip_b=None, *, view: str = "square", metric: str = "paper",
                 joints="paper", root: str = "heading-free", weights=None,
                 theta_max: float = DEFAULT_THETA_MAX, max_side: int = MAX_SIDE,
                 tile: int = DEFAULT_TILE) -> SpectrumPicture:
    """The bilateral spectrum picture of a clip (or the cross-spectrum of two),
    any length, bounded memory (module docstring). -> SpectrumPicture."""
    s = clip_states(clip_a, clip_b, joints=joints, root=root, weights=weights)
    return states_picture(s.a, None if s.is_self else s.b, twins=s.twins, fps=s.fps_a,
                          vs_fps=s.fps_b, view=view, metric=metric, weights=s.weights,
                          theta_max=theta_max, max_side=max_side, tile=tile,
                          title=_title(s, metric), info=_info(s, metric))


def spectra_picture(spectra, *, view: str = "square", theta_max: float = DEFAULT_THETA_MAX,
                    max_side: int = MAX_SIDE) -> SpectrumPicture:
    """The picture of spectra already held whole (a :class:`~bmsdb.spectra.ClipSpectra`),
    decimated the same way as :func:`clip_picture`."""
    s = spectra.states
    if view == "triangle" and not s.is_self:
        raise ParameterError("the triangle view shows one clip's spectrum; "
                             "use the square view for a cross-spectrum")
    na, nb = spectra.Z.shape
    block = block_for(max(na, nb), max_side)
    tile = SpectrumTile(slice(0, na), slice(0, nb), spectra.Z, spectra.Zs)
    z, zs = block_means([tile], (na, nb), block)
    return render_spectra(z, zs, view=view, fps=s.fps_a, vs_fps=s.fps_b, block=block,
                          frames=(na, nb), contrast=ContrastMap(spectra.metric, theta_max),
                          title=_title(s, spectra.metric), info=_info(s, spectra.metric))


def stored_picture(spectra, *, view: str = "square", theta_max: float = DEFAULT_THETA_MAX,
                   clip: str = "") -> SpectrumPicture:
    """The picture of a clip's stored spectrum (a
    :class:`~bmsdb.spectra.stored.StoredSpectra`): the block means of its coarse
    level, one pixel per ``spectra.block`` clip frames, drawn as :func:`clip_picture`
    draws its own (those average every frame pair; these the analysis frames')."""
    p = spectra.params
    z, zs = spectra.coarse_spectra()
    n = spectra.clip_frames
    title = (f"{clip}: Z red, Z* cyan; {p.metric} metric, {p.joints} joints "
             f"({len(spectra.joint_names)}), root {p.root}")
    info = {"clip": clip, "vs": None, "metric": p.metric, "joints": p.joints,
            "joint_names": list(spectra.joint_names), "root": p.root, "stored": True}
    return render_spectra(z, zs, view=view, fps=spectra.fps, block=spectra.block, frames=(n, n),
                          contrast=ContrastMap(p.metric, theta_max), title=title, info=info)


# ---- motifs drawn on the triangle ------------------------------------------------

def _rgb(colour: str) -> tuple[int, int, int]:
    return tuple(int(colour[k:k + 2], 16) for k in (1, 3, 5))


#: One colour per motif, from the motif table.
MOTIF_COLOURS = {k.name: _rgb(k.colour) for k in MOTIF_TABLE}
_ROW_H = 14


def annotate_motifs(picture: SpectrumPicture, findings) -> SpectrumPicture:
    """The triangle view with its motifs marked: paired motifs as lines along
    their stripe (parallel: repeats; perpendicular: palindromes) or a ring at a
    repeated state, and every motif's interval as a bar in a timeline strip under
    the time axis, one row per motif. ``findings``: dicts or objects with motif,
    start, end, partner_start, partner_end (frames). -> a new SpectrumPicture."""
    meta = picture.metadata
    if meta.get("view") != "triangle":
        raise ParameterError("motifs are marked on the triangle view (--view triangle)")
    rows = [f if isinstance(f, dict) else f.to_dict() for f in findings]
    kinds = [m for m in MOTIF_COLOURS if any(r["motif"] == m for r in rows)]
    x0, y0, x1, y1 = picture.box
    per_pixel = meta["scale"] / meta["block"]           # pixels per frame along time

    def at(i, j):  # frame pair (i <= j) -> pixel on the turned triangle
        return x0 + (i + j) / 2 * per_pixel, y1 - (j - i) / 2 * per_pixel

    old = picture.image
    strip = len(kinds) * _ROW_H + (8 if kinds else 0)
    label_w = 190 if kinds else 0       # motif names beside the timeline rows
    canvas = Image.new("RGB", (max(old.width, x1 + label_w), old.height + strip), _BACKGROUND)
    # the strip goes between the axis and the legend: shift the legend down
    split = y1 + _AXIS_H
    canvas.paste(old.crop((0, 0, old.width, split)), (0, 0))
    canvas.paste(old.crop((0, split, old.width, old.height)), (0, split + strip))
    draw = ImageDraw.Draw(canvas)
    font = _font(11)
    for r in rows:
        colour = MOTIF_COLOURS.get(r["motif"], _INK)
        ps, pe = r.get("partner_start"), r.get("partner_end")
        if ps is not None and pe is not None:
            if r["motif"] in ("state_repetition", "reflected_state_repetition"):
                cx, cy = at(*sorted(((r["start"] + r["end"]) / 2, (ps + pe) / 2)))
                draw.ellipse([cx - 5, cy - 5, cx + 5, cy + 5], outline=colour, width=2)
            elif "palindromic" in r["motif"]:
                draw.line([at(r["start"], pe), at(r["end"], ps)], fill=colour, width=2)
            else:
                draw.line([at(r["start"], ps), at(r["end"], pe)], fill=colour, width=2)
    for k, motif in enumerate(kinds):
        y = split + 4 + k * _ROW_H
        colour = MOTIF_COLOURS[motif]
        for r in rows:
            if r["motif"] != motif:
                continue
            spans = [(r["start"], r["end"])]
            if r.get("partner_start") is not None:
                spans.append((r["partner_start"], r["partner_end"]))
            for a, b in spans:   # the interval, and its partner (repeat, mirror, reversal)
                left = at(a, a)[0]
                draw.rectangle([left, y + 2, max(at(b, b)[0], left + 2), y + _ROW_H - 3],
                               fill=colour, outline=_INK)
        draw.text((x1 + 6, y), motif.replace("_", " "), fill=_INK, font=font)
    info = dict(meta)
    info["motifs"] = [{k: r.get(k) for k in ("motif", "start", "end", "partner_start",
                                              "partner_end")} for r in rows]
    return SpectrumPicture(canvas, info)
