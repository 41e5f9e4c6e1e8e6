"""Spectrum pictures: the contrast map, stripes a reader can see on a real walk,
the triangle's geometry, the PNG's metadata, and bounded memory for long clips."""
from __future__ import annotations

import io
import json
import tracemalloc

import numpy as np
import pytest
from PIL import Image

import bmsdb
from bmsdb import spectra as sp
from bmsdb.errors import ParameterError
from bmsdb.kinematics import mirror_permutation
from bmsdb.picture import (ContrastMap, bilateral_rgb, clip_picture, spectra_picture,
                           states_picture, triangle_pixels)
from conftest import FIXTURES


def _spectrum_pixels(picture) -> np.ndarray:
    x0, y0, x1, y1 = picture.box
    return np.asarray(picture.image)[y0:y1, x0:x1].astype(float)


def test_contrast_map_is_linear_in_the_equivalent_angle():
    cmap = ContrastMap("paper", 30.0)
    z = 1.0 - sp.distance_from_angle([0.0, 15.0, 30.0, 60.0])
    np.testing.assert_allclose(cmap(z), [1.0, 0.5, 0.0, 0.0], atol=1e-6)
    # the point of the map: Z = 0.95 and Z = 0.99 are far apart, not both white
    assert cmap(0.99) - cmap(0.95) > 0.4
    chordal = ContrastMap("chordal", 20.0)
    assert chordal(1.0 - sp.distance_from_angle(10.0, "chordal")) == pytest.approx(0.5, abs=1e-6)
    rgb = bilateral_rgb(np.array([[1.0]]), np.array([[0.5]]), cmap)
    assert rgb.tolist() == [[[255, 0, 0]]]
    with pytest.raises(ParameterError):
        ContrastMap("paper", 0.0)


def test_the_walk_shows_its_stripes(walk):
    gait = sp.clip_gait(walk)
    picture = clip_picture(walk)
    pixels = _spectrum_pixels(picture)
    scale, block = picture.metadata["scale"], picture.metadata["block"]
    assert pixels.shape[0] == pixels.shape[1] == walk.frames * scale // block

    def along(lag, channel):
        return np.diagonal(pixels[..., channel], int(round(lag * scale / block))).mean()

    stride, half = gait.stride, gait.mirror_lag
    # red (Z) stripe at the stride, clearly above the quarter and half strides
    assert along(stride, 0) > 150 and along(stride, 0) > along(half, 0) + 100
    assert along(stride, 0) > along(stride / 4, 0) + 100
    # cyan (Z*) stripe at half the stride, clearly above the axis and the stride
    assert along(half, 1) > along(0, 1) + 60 and along(half, 1) > along(stride, 1) + 60
    assert along(0, 0) == 255.0  # the identity axis


def test_triangle_view_turns_the_upper_triangle(walk):
    gait = sp.clip_gait(walk)
    picture = clip_picture(walk, view="triangle")
    pixels = _spectrum_pixels(picture)
    scale, block = picture.metadata["scale"], picture.metadata["block"]
    height, width = pixels.shape[:2]
    assert width == walk.frames * scale // block and height == (width + 1) // 2
    assert pixels[0, 0].tolist() == [255, 255, 255]          # outside: background
    assert pixels[-1, width // 2, 0] == 255                  # the identity axis at the bottom

    def row_at(lag):  # lag in frames is 2·height up the picture
        row = pixels[height - 1 - int(round(lag / 2 * scale / block))]
        return row[~np.all(row == 255, axis=-1)]

    assert row_at(gait.stride)[:, 0].mean() > row_at(gait.mirror_lag)[:, 0].mean() + 100
    assert row_at(gait.mirror_lag)[:, 1].mean() > row_at(gait.stride)[:, 1].mean() + 60
    # the pure geometry: square pixel (i, j) lands at t = (i + j)/2, h = (j − i)/2
    square = np.zeros((4, 4, 3), np.uint8)
    square[0, 3] = 9                                         # the corner: largest lag
    square[np.arange(4), np.arange(4)] = 7                   # the identity axis
    tri, inside = triangle_pixels(square, scale=2)
    assert tri.shape == (4, 8, 3)
    assert inside.sum(axis=1).tolist() == [2, 4, 6, 8]       # symmetric rows up to the apex
    assert tri[0, 3:5, 0].tolist() == [9, 9]                 # the apex, centred
    assert (tri[-1, :, 0] == 7).all()                        # the bottom row is the axis
    assert (tri[:-1][inside[:-1]][:, 0] != 7).all()          # and only the bottom row


def test_png_records_the_contrast_map_and_draws_the_legend(walk, tmp_path):
    picture = clip_picture(walk, theta_max=25.0)
    path = tmp_path / "walk.png"
    picture.save(path)
    with Image.open(path) as im:
        meta = json.loads(im.text["bmsdb"])
        assert "theta/25 deg" in im.text["Description"]
        rgb = np.asarray(im.convert("RGB"))
    assert meta["contrast"]["theta_max_deg"] == 25.0
    assert meta["contrast"]["channels"] == "R = Z, G = B = Z*"
    assert meta["clip"] == "07_01" and meta["joints"] == "paper" and len(meta["joint_names"]) == 15
    below = rgb[picture.box[3] + 40:]  # legend bars: pure red and pure cyan at 0°
    assert np.any(np.all(below == (255, 0, 0), axis=-1))
    assert np.any(np.all(below == (0, 255, 255), axis=-1))
    assert not list(tmp_path.glob("*.tmp*"))


def test_cross_spectrum_picture(walk, run_clip):
    picture = clip_picture(walk, run_clip)
    pixels = _spectrum_pixels(picture)
    scale = picture.metadata["scale"]
    assert pixels.shape[:2] == (316 * scale, 141 * scale)
    assert picture.metadata["vs"] == "09_06"
    with pytest.raises(ParameterError, match="triangle"):
        clip_picture(walk, run_clip, view="triangle")


def test_picture_from_whole_arrays_matches_the_tiled_picture(dance):
    tiled = np.asarray(clip_picture(dance).image, dtype=int)
    whole = np.asarray(spectra_picture(sp.clip_spectra(dance)).image, dtype=int)
    assert tiled.shape == whole.shape
    assert np.abs(tiled - whole).max() <= 1  # float32 tiles vs float64 arrays


def _long_states(min_frames=10_000):
    """The bundled clips one after another, again and again (real motion)."""
    parts, skeleton = [], None
    for name in ("07_01", "09_06", "05_11"):
        clip = bmsdb.read_clip(FIXTURES / f"{name}.amc")
        q, names = clip.states()
        parts.append(q)
        skeleton = clip.skeleton
    one_round = np.concatenate(parts)
    q = np.concatenate([one_round] * -(-min_frames // len(one_round)))
    return q, mirror_permutation(skeleton, names)


def test_long_clip_picture_stays_in_bounded_memory():
    q, twins = _long_states()
    n, j = q.shape[:2]
    assert n >= 10_000
    bound = 40e6 + 200 * j * n          # the bound stated in bmsdb.picture
    # compile outside the measurement: every kernel the long path uses (block
    # means over tiles, both metrics), on a prefix just long enough to take it
    for metric in ("paper", "chordal"):
        states_picture(q[:2100], twins=twins, fps=120.0, metric=metric)
    for metric in ("paper", "chordal"):
        tracemalloc.start()
        try:
            picture = states_picture(q, twins=twins, fps=120.0, metric=metric)
            peak = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
        assert peak < bound, f"{metric}: peak {peak / 1e6:.1f} MB over {bound / 1e6:.1f} MB"
        assert peak < 0.2 * n * n * 4       # far below even one float32 N×N array
        assert max(picture.metadata["pixels"]) <= 1024
        assert picture.metadata["block"] == -(-n // 1024)
    # decimated, the long spectrum still shows the repeats: each round of clips
    # matches the next one (a bright stripe of Z at the lag of one round)
    pixels = _spectrum_pixels(picture)
    lag = int(round(1048 / picture.metadata["block"]))
    assert np.diagonal(pixels[..., 0], lag).mean() > np.diagonal(pixels[..., 0],
                                                                 lag // 2).mean() + 50


def test_png_bytes_round_trip(walk):
    data = clip_picture(walk.slice(0, 100)).png_bytes()
    with Image.open(io.BytesIO(data)) as im:
        assert im.format == "PNG" and "bmsdb" in im.text


def test_annotated_triangle_marks_the_walks_motifs(tmp_path):
    """--annotate: the anti-phase bar spans the walk and the stride stripe is drawn."""
    import json
    import subprocess
    import sys

    from PIL import Image

    from conftest import FIXTURES
    out = tmp_path / "walk.png"
    done = subprocess.run([sys.executable, "-m", "bmsdb_cli", "spectrum", str(FIXTURES / "07_01.amc"),
                           "--view", "triangle", "--annotate", "-o", str(out)],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    image = Image.open(out)
    meta = json.loads(image.text["bmsdb"])
    assert {"anti_phase", "path_repetition"} <= {m["motif"] for m in meta["motifs"]}
    pixels = np.asarray(image.convert("RGB"))
    magenta = np.all(pixels == (255, 0, 160), axis=-1)        # the anti-phase colour
    x0, _, x1, y1 = meta["box"]
    rows = np.flatnonzero(magenta[y1:, x0:x1].sum(axis=1) > 0.9 * (x1 - x0))
    assert rows.size > 0                                       # a bar under the whole axis
    square = subprocess.run([sys.executable, "-m", "bmsdb_cli", "spectrum", str(FIXTURES / "07_01.amc"),
                             "--annotate", "-o", str(tmp_path / "sq.png")], capture_output=True, text=True)
    assert square.returncode == 2 and "triangle" in square.stderr
