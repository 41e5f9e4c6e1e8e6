"""The planar coding of a stored spectrum's arrays (clip format 5,
bmsdb/store/planar.py): lossless on real bands and on any codes, the same as a
plain-Python decoder, and what a clip file holds decodes to what was computed."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import bmsdb
from bmsdb.spectra.stored import NO_PAIR, SpectraParams, clip_stored_spectra, spectra_params
from bmsdb.store import planar
from bmsdb.store.hdf5 import ClipFile, write_clip_file
from bmsdb.io.formats import read_source
from bmsdb.store.encoding import decode_decimal, encode_decimal

import naive_planar

ROOT = Path(__file__).resolve().parent.parent
SHARED = ROOT.parent / "shared" / "mocap"
SHARED_CLIPS = sorted((SHARED / "cmu").glob("*.amc")) + sorted((SHARED / "bvh").rglob("*.bvh"))
FEW = [SHARED / "bvh" / "bandai" / "dataset-1_dance-short_normal_001.bvh",
       SHARED / "cmu" / "05_02.amc", SHARED / "bvh" / "iclone" / "002_03.bvh"]


def band_with_end(values: np.ndarray) -> np.ndarray:
    b = np.asarray(values, dtype=np.uint16).copy()
    b[planar.past_end(b.shape)] = NO_PAIR
    return b


@pytest.mark.parametrize("shape", [(1, 1), (2, 1), (5, 5), (7, 3), (9, 12), (40, 17)])
def test_any_codes_round_trip_and_match_the_plain_decoder(shape):
    rng = np.random.default_rng(sum(shape))
    for values in (rng.integers(0, 65535, shape),            # wraps modulo 2**16 everywhere
                   np.cumsum(rng.integers(-3, 4, shape), axis=1) + 30000):
        b = band_with_end(values)
        r = planar.encode_band(b)
        assert r.dtype == np.uint16 and r.shape == b.shape
        assert np.array_equal(planar.decode_band(r), b)
        assert naive_planar.decode_band(r.tolist()) == b.tolist()
        if shape[1] > 2:                                      # far lags in steps of 10 codes
            far = b.copy()
            far[:, 2:] = np.where(far[:, 2:] == NO_PAIR, NO_PAIR, far[:, 2:] // 10 * 10 % 65530)
            r = planar.encode_band(far, 2, 10)
            assert np.array_equal(planar.decode_band(r, 2, 10), far)
            assert naive_planar.decode_band(r.tolist(), 2, 10) == far.tolist()


def test_the_coder_refuses_what_it_cannot_code():
    b = band_with_end(np.ones((4, 4)))
    with pytest.raises(ValueError, match="NO_PAIR"):
        planar.encode_band(np.ones((4, 4), np.uint16))     # no NO_PAIR past the end
    with pytest.raises(ValueError, match="multiples"):
        planar.encode_band(b, 1, 10)
    with pytest.raises(ValueError, match="symmetric"):
        planar.encode_symmetric(np.arange(9, dtype=np.uint16).reshape(3, 3))
    s = np.array([[0, 5], [5, 0]], np.uint16)
    assert np.array_equal(planar.decode_symmetric(planar.encode_symmetric(s)), s)


def test_zigzag_maps_small_residuals_of_either_sign_to_small_codes():
    r = np.array([0, -1, 1, -2, 2, 32767, -32768], np.int16).view(np.uint16)
    z = planar.zigzag(r)
    assert z.tolist() == [0, 1, 2, 3, 4, 65534, 65535]
    assert np.array_equal(planar.unzigzag(z), r)
    assert [naive_planar.unzigzag(int(v)) for v in z] == [0, -1, 1, -2, 2, 32767, -32768]


def _round_trip(path: Path, tmp_path: Path) -> None:
    clip = bmsdb.read_clip(path)
    stored = clip_stored_spectra(clip)
    for band in (stored.band_z, stored.band_zs):
        r = planar.encode_band(band)
        assert np.array_equal(planar.decode_band(r), band)
    for c in (stored.z_mean, stored.zs_mean, stored.z_min, stored.zs_min):
        assert np.array_equal(c, c.T)           # exactly symmetric: stored as its upper band
        assert np.array_equal(planar.decode_symmetric(planar.encode_symmetric(c)), c)
    # the exact source values: bit for bit through their decimal form
    values = clip.motion.values
    e = encode_decimal(values)
    assert e is not None
    back = decode_decimal(e.mantissa, e.exponent, e.exception_index, e.exception_value)
    assert np.array_equal(back.view(np.uint64), values.view(np.uint64))
    # and through a clip file: every array coded, decoded to the same codes
    file = tmp_path / f"{path.stem}.h5"
    write_clip_file(file, clip, skeleton_text=read_source(path).skeleton_text,
                    content_sha256="0" * 64, quaternions="none", spectra=stored)
    with ClipFile(file) as f:
        back = f.read_spectra()           # checks the codes' hash too
        assert f.read_motion().values.tobytes() == values.tobytes()
        coded = {k for k, v in f._h5["spectra"].items()}
    for got, want in zip(back.arrays().values(), stored.arrays().values()):
        assert np.array_equal(got, want)
    assert coded == {"frames", "band", "coarse"}


@pytest.mark.parametrize("path", FEW, ids=lambda p: p.stem)
def test_a_few_shared_clips_round_trip(path, tmp_path):
    if not path.exists():
        pytest.skip(f"{path} is absent (../shared)")
    _round_trip(path, tmp_path)


@pytest.mark.slow
@pytest.mark.parametrize("path", SHARED_CLIPS, ids=lambda p: p.stem)
def test_every_shared_clip_round_trips(path, tmp_path):
    _round_trip(path, tmp_path)


def test_a_coarser_far_step_round_trips_through_a_file(tmp_path):
    """The option ``far_step_deg`` (off by default): far codes multiples of it,
    stored in its units, read back the same."""
    clip = bmsdb.read_clip(ROOT / "fixtures" / "cmu" / "09_06.amc")
    base = spectra_params()
    params = SpectraParams(**{**base.to_dict(), "exact_lags": 5, "far_step_deg": 0.1})
    stored = clip_stored_spectra(clip, params)
    far = stored.band_z[:, 5:]
    assert np.all(far[far != NO_PAIR] % 10 == 0) and np.any(far[far != NO_PAIR])
    assert params.far_factor == 10 and params.far_max_error_deg == pytest.approx(0.05)
    file = tmp_path / "far.h5"
    write_clip_file(file, clip, skeleton_text=(ROOT / "fixtures" / "cmu" / "09.asf").read_text(),
                    content_sha256="0" * 64, quaternions="none", spectra=stored)
    with ClipFile(file) as f:
        back = f.read_spectra()
        coding = json.loads(f._h5["spectra"].attrs["header"])["coding"]
    assert coding["band/z"] == {"predictor": "planar-band", "far_from": 5, "far_factor": 10}
    assert np.array_equal(back.band_z, stored.band_z) and back.params == params
