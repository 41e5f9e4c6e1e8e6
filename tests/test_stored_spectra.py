"""The stored spectrum (clip format 3, ``/spectra``): what ingest writes agrees
with a direct computation on real clips, stays linear in a long take's length,
serves motif analysis, pictures and check/repair, and older archives gain it."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

import bmsdb
from bmsdb.archive import Archive
from bmsdb.compose import concatenate
from bmsdb.motifs import analyse_clip, analysis_frames
from bmsdb.picture import stored_picture
from bmsdb.retrieval import clip_motifs, motif_query, phrase_query
from bmsdb.spectra import bilateral_spectra, block_mean_spectra, clip_states, equivalent_angle
from bmsdb.spectra.stored import (NO_PAIR, clip_stored_spectra, decode_angles, encode_angles,
                                  spectra_params)
from bmsdb.spectra.stored import spectra_difference_deg
from bmsdb.store.hdf5 import ClipFile, put_spectra, read_stored_spectra, write_clip_file
from bmsdb.store.planar import decode_band
from bmsdb.store.spectra_check import sample_rows

import naive_planar

ROOT = Path(__file__).resolve().parent.parent
FIXTURES = ROOT / "fixtures"
CMU = FIXTURES / "cmu"
BVH = FIXTURES / "bvh" / "002_01.bvh"
SHARED = ROOT.parent / "shared" / "mocap"
BANDAI = SHARED / "bvh" / "bandai"
PARAMS = spectra_params()
TOLERANCE = PARAMS.max_error_deg + 1e-9
FAR_TOLERANCE = PARAMS.far_max_error_deg + 1e-9      # lags from exact_lags on (as the exact ones)
COARSE_TOLERANCE = PARAMS.coarse_step_deg / 2 + 1e-9


def shared(path: Path) -> Path:
    if not path.exists():
        pytest.skip(f"{path} is absent (../shared)")
    return path


@pytest.fixture(scope="module")
def clips():
    """Real clips of both rigs and formats: CMU run and walk, the iClone BVH walk."""
    meta = CMU / "cmu-mocap-index.tsv"
    return {"09_06": bmsdb.read_clip(CMU / "09_06.amc", meta=meta),
            "07_01": bmsdb.read_clip(CMU / "07_01.amc", meta=meta),
            "05_11": bmsdb.read_clip(CMU / "05_11.amc", meta=meta),
            "002_01": bmsdb.read_clip(BVH)}


# ---- slow, obvious references ---------------------------------------------------------
def reference_band(theta: np.ndarray, width: int) -> np.ndarray:
    """band[i, k] = theta[i, i + k], past exact_lags no more than the ceiling; NaN past the end."""
    m = theta.shape[0]
    out = np.full((m, width), np.nan)
    for i in range(m):
        for k in range(width):
            if i + k < m:
                value = theta[i, i + k]
                out[i, k] = value if k < PARAMS.exact_lags else min(value, PARAMS.far_ceiling_deg)
    return out


def reference_blocks(spectrum: np.ndarray, groups: np.ndarray):
    """Per pair of groups the mean of the spectrum and its largest value."""
    p = groups.max() + 1
    means, highs = np.empty((p, p)), np.empty((p, p))
    for a in range(p):
        for b in range(p):
            cell = spectrum[np.ix_(groups == a, groups == b)]
            means[a, b], highs[a, b] = cell.mean(), cell.max()
    return means, highs


def direct(clip):
    s = clip_states(clip)
    idx = analysis_frames(clip.frames, clip.fps, PARAMS.analysis_fps)
    z, zs = bilateral_spectra(s.a[idx], twins=s.twins)
    return s, idx, z, zs


# ---- agreement with a direct computation ----------------------------------------------
@pytest.mark.parametrize("name", ["09_06", "07_01", "002_01"])
def test_band_and_coarse_level_agree_with_a_direct_computation(clips, name):
    clip = clips[name]
    stored = clip_stored_spectra(clip)
    s, idx, z, zs = direct(clip)
    assert np.array_equal(stored.frames, idx) and stored.width == min(PARAMS.lag_bound, idx.size)
    for band, spectrum in zip(stored.band_angles(), (z, zs)):
        expected = reference_band(equivalent_angle(1.0 - spectrum), stored.width)
        assert np.array_equal(np.isnan(band), np.isnan(expected))
        assert np.nanmax(np.abs(band - expected)) <= TOLERANCE
    groups = idx // stored.block
    assert stored.z_mean.shape == (-(-clip.frames // stored.block),) * 2
    assert stored.z_mean.shape[0] <= PARAMS.coarse_max_side
    minima = stored.coarse_minima_deg()
    for k, spectrum in enumerate((z, zs)):
        means, highs = reference_blocks(spectrum, groups)
        got_mean = equivalent_angle(1.0 - stored.coarse_spectra()[k])
        assert np.max(np.abs(got_mean - equivalent_angle(1.0 - means))) <= COARSE_TOLERANCE
        assert np.max(np.abs(minima[k] - equivalent_angle(1.0 - highs))) <= COARSE_TOLERANCE


def test_coarse_level_of_a_30_fps_take_is_block_mean_spectra(clips):
    """At 30 fps every frame is an analysis frame: the coarse means are the library's
    block means of the whole clip, and the band reaches the lag bound."""
    clip = bmsdb.read_clip(shared(BANDAI / "dataset-1_dance-short_normal_001.bvh"))
    stored = clip_stored_spectra(clip)
    assert stored.frames.size == clip.frames > PARAMS.lag_bound == stored.width
    s = clip_states(clip)
    z, zs = block_mean_spectra(s.a, twins=s.twins, block=stored.block, dtype=np.float64)
    for got, want in zip(stored.coarse_spectra(), (z, zs)):
        assert np.max(np.abs(equivalent_angle(1.0 - got) - equivalent_angle(1.0 - want))) <= COARSE_TOLERANCE
    # the band's last lag, against the spectra at that lag
    lag = stored.width - 1
    qa, qb = s.a[:-lag], s.a[lag:]
    dots = np.abs(np.einsum("njc,njc->nj", qa, qb)).mean(axis=1)
    theta = np.minimum(equivalent_angle(1.0 - dots), PARAMS.far_ceiling_deg)
    band = stored.band_angles()[0]
    assert np.max(np.abs(band[:-lag, lag] - theta)) <= FAR_TOLERANCE
    assert np.all(np.isnan(band[-lag:, lag]))


def test_codes_round_trip_within_half_a_step():
    theta = np.linspace(0.0, 180.0, 100_001)
    back = decode_angles(encode_angles(theta, PARAMS.step_deg), PARAMS.step_deg)
    assert np.max(np.abs(back - theta)) <= PARAMS.max_error_deg + 1e-12
    assert np.isnan(decode_angles(np.array([NO_PAIR], np.uint16), PARAMS.step_deg)[0])


def test_z_star_is_symmetric_so_one_side_of_the_band_holds_it(clips):
    _, _, z, zs = direct(clips["002_01"])
    assert np.max(np.abs(zs - zs.T)) < 1e-12 and np.max(np.abs(z - z.T)) < 1e-12


# ---- a long take stays linear ------------------------------------------------------
def test_a_long_takes_stored_size_grows_linearly(clips, tmp_path):
    parts = [clips["07_01"], clips["05_11"], clips["09_06"]]
    unit = concatenate(parts, name="unit")
    sizes = {}
    for copies in (8, 16):   # 2.4 and 4.8 minutes at 120 fps: past the 60 s lag bound
        take = concatenate([unit] * copies, name=f"take{copies}")
        text = tmp_path / f"take{copies}.amc"
        take.write(text, "amc")
        stored = clip_stored_spectra(take)
        assert stored.width == PARAMS.lag_bound < stored.frames.size
        path = tmp_path / f"take{copies}.h5"
        write_clip_file(path, take, skeleton_text=(CMU / "07.asf").read_text(),
                        content_sha256="0" * 64, quaternions="none", spectra=stored)
        with h5py.File(path) as f:
            spectra_bytes = sum(f["spectra"][n].id.get_storage_size() for n in
                                ("band/z", "band/zs", "coarse/z_mean", "coarse/zs_mean",
                                 "coarse/z_min", "coarse/zs_min"))
        sizes[copies] = (take.frames, spectra_bytes, path.stat().st_size, text.stat().st_size)
    (n1, s1, f1, t1), (n2, s2, f2, t2) = sizes[8], sizes[16]
    assert n2 == 2 * n1
    assert 1.8 < s2 / s1 < 2.2          # the band: M × W values; the coarse level: ~32·M cells
    assert 1.8 < f2 / f1 < 2.2
    assert f1 <= t1 and f2 <= t2        # and the file stays within its text


# ---- motif analysis from the stored band ------------------------------------------------
def _key(f):
    return (f.motif, f.start, f.end, f.partner_start, f.partner_end,
            None if f.period is None else round(f.period, 3))


def assert_same_findings(clip, from_states, from_band):
    """The same findings: equal where no value sits within the quantisation step of
    a threshold or a tie; else the same motif within one analysis frame."""
    step = int(np.ceil(clip.fps / PARAMS.analysis_fps))
    a, b = from_states.findings, from_band.findings
    assert len(a) == len(b) and from_states.segments == from_band.segments
    exact = set(map(_key, a)) & set(map(_key, b))
    assert len(exact) >= 0.9 * len(a)
    for f in a:
        if _key(f) in exact:
            continue
        near = [g for g in b if g.motif == f.motif and abs(g.start - f.start) <= step
                and abs(g.end - f.end) <= step]
        assert near, f"no finding from the band matches {f}"
    for f, g in zip(sorted(a, key=_key), sorted(b, key=_key)):
        if _key(f) == _key(g):
            assert abs(f.score - g.score) < 0.01
    assert np.max(np.abs(from_states.clip_descriptor - from_band.clip_descriptor)) < 0.01


@pytest.mark.parametrize("name", ["07_01", "05_11", "002_01"])
def test_motif_analysis_from_the_stored_band_finds_what_the_states_give(clips, name):
    clip = clips[name]
    from_states = analyse_clip(clip)
    assert from_states.findings
    assert_same_findings(clip, from_states, analyse_clip(clip, spectra=clip_stored_spectra(clip)))


@pytest.mark.parametrize("path", [SHARED / "cmu" / "55_27.amc", SHARED / "cmu" / "13_29.amc",
                                  BANDAI / "dataset-1_dance-short_normal_001.bvh",
                                  BANDAI / "dataset-1_kick_normal_001.bvh"])
def test_motif_analysis_from_the_band_on_long_shared_takes(path):
    """Takes with repetitions 20-40 s apart, and one longer than the 60 s window."""
    clip = bmsdb.read_clip(shared(path))
    from_states = analyse_clip(clip)
    assert len(from_states.findings) >= 4
    assert_same_findings(clip, from_states, analyse_clip(clip, spectra=clip_stored_spectra(clip)))


def test_a_band_of_other_settings_is_refused(clips):
    from bmsdb.errors import ParameterError
    stored = clip_stored_spectra(clips["07_01"])
    with pytest.raises(ParameterError, match="chordal"):
        analyse_clip(clips["07_01"], metric="chordal", spectra=stored)
    with pytest.raises(ParameterError, match="other analysis frames"):
        analyse_clip(clips["09_06"], spectra=stored)


# ---- the archive: ingest, pictures, check and repair --------------------------------
@pytest.fixture(scope="module")
def archive_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("stored") / "archive"
    with Archive.init(root) as archive:
        report = archive.ingest([CMU / "07_01.amc", CMU / "09_06.amc", BVH],
                                meta=CMU / "cmu-mocap-index.tsv")
        assert report.ok and len(report.ingested) == 3
    return root


def test_ingest_stores_the_spectrum_and_files_stay_within_their_text(archive_root, clips):
    sources = {"07_01": CMU / "07_01.amc", "09_06": CMU / "09_06.amc", "002_01": BVH}
    with Archive.open(archive_root) as archive:
        for name, source in sources.items():
            path = archive.clip_path(name)
            assert path.stat().st_size <= source.stat().st_size
            with ClipFile(path) as f:
                assert f.version == 5 and f.quaternion_storage == "none"
                stored = f.read_spectra()
                attrs = json.loads(f._h5["spectra"].attrs["header"])
                # format 5: the bands and coarse matrices are stored coded (planar
                # residuals, bmsdb/store/planar.py), and decode to the codes
                assert set(attrs["coding"]) == {"band/z", "band/zs", "coarse/z_mean",
                                                "coarse/zs_mean", "coarse/z_min", "coarse/zs_min"}
                raw = f._h5["spectra/band/z"][()]
                assert not np.array_equal(raw, stored.band_z)
                assert np.array_equal(decode_band(raw), stored.band_z)
                assert np.array_equal(naive_planar.decode_band(raw.tolist()), stored.band_z.tolist())
            assert attrs["metric"] == "paper" and attrs["joints"] == "paper"
            assert attrs["root"] == "heading-free" and attrs["step_deg"] == PARAMS.step_deg
            fresh = clip_stored_spectra(archive.load_clip(name))
            for got, want in zip(stored.arrays().values(), fresh.arrays().values()):
                assert np.array_equal(got, want)
            # the exact values and the quaternions that follow from them
            loaded = archive.load_clip(name)
            assert np.array_equal(loaded.motion.values, clips[name].motion.values)
            assert np.array_equal(loaded.quaternions, clips[name].quaternions)


def test_the_stored_picture_is_the_coarse_level(archive_root):
    with Archive.open(archive_root) as archive:
        stored = read_stored_spectra(archive.clip_path("07_01"))
    picture = stored_picture(stored, view="square", clip="07_01")
    meta = picture.metadata
    assert meta["block"] == stored.block and meta["frames"] == 316
    assert meta["pixels"] == [stored.z_mean.shape[0]] * 2
    x0, y0 = meta["box"][:2]
    rgb = np.asarray(picture.image)[y0:y0 + meta["pixels"][0] * meta["scale"]:meta["scale"],
                                    x0:x0 + meta["pixels"][1] * meta["scale"]:meta["scale"]]
    theta = decode_angles(stored.z_mean, PARAMS.coarse_step_deg)
    expected = np.rint(np.clip(1.0 - theta / 30.0, 0, 1) * 255)
    assert np.max(np.abs(rgb[..., 0].astype(int) - expected)) <= 1


def copy_of(root: Path, tmp_path: Path) -> Path:
    out = tmp_path / root.name
    shutil.copytree(root, out)
    return out


def test_check_finds_and_repair_mends_missing_damaged_and_stale_spectra(archive_root, tmp_path):
    root = copy_of(archive_root, tmp_path)
    with Archive.open(root) as archive:
        assert archive.check().ok
        payloads = {c["name"]: archive.describe(c["name"]) for c in archive.list_clips()}
        missing, damaged, stale = (archive.clip_path(n) for n in ("07_01", "09_06", "002_01"))
        with h5py.File(missing, "r+") as f:
            del f["spectra"]
        with h5py.File(damaged, "r+") as f:
            f["spectra/band/z"][0, :4] = 7          # flipped codes: the hash no longer holds
        wrong = read_stored_spectra(stale)
        wrong.band_zs[:, 1] = np.where(wrong.band_zs[:, 1] == NO_PAIR, NO_PAIR, 1200)
        put_spectra(stale, tmp_path / "stale.tmp", wrong)   # a consistent hash of wrong values
        found = {p.clip: p.kind for p in archive.check().problems}
        assert found == {"07_01": "missing-spectra", "09_06": "damaged-spectra",
                         "002_01": "stale-spectra"}
        repaired = archive.check(repair=True)
        assert repaired.ok and all(p.repaired for p in repaired.problems)
        assert archive.check().ok
        for name in payloads:
            fresh = clip_stored_spectra(archive.load_clip(name))
            stored = read_stored_spectra(archive.clip_path(name))
            for got, want in zip(stored.arrays().values(), fresh.arrays().values()):
                assert np.array_equal(got, want)
            assert archive.describe(name)["payload_sha256"] == payloads[name]["payload_sha256"]


def test_the_check_recomputes_an_even_sample():
    rows = list(range(20))
    assert sample_rows(rows, 8) == [0, 3, 5, 8, 11, 14, 16, 19]
    assert sample_rows(rows[:5], 8) == rows[:5]


def _check_an_old_archive(root, version: int, check_file) -> None:
    """An archive kept from an older clip format: its two clips read back exactly
    as their sources, their stored spectra equal a recomputation with the file's
    own parameters, and motif and phrase queries and check answer. ``check_file``
    (ClipFile, name) asserts what is particular to the format and returns the
    stored spectrum."""
    (root / "tmp").mkdir(exist_ok=True)
    with Archive.open(root) as archive:
        assert sorted(c["name"] for c in archive.list_clips()) == ["002_01", "09_06"]
        assert archive.list_clips([("name", "09_06")])[0]["metadata"]["description"]
        for name, source in (("09_06", CMU / "09_06.amc"), ("002_01", BVH)):
            with ClipFile(archive.clip_path(name)) as f:
                assert f.version == version
                stored = check_file(f, name)
            clip = archive.load_clip(name)
            original = bmsdb.read_clip(source)
            assert np.array_equal(clip.motion.values, original.motion.values)
            assert np.array_equal(clip.quaternions, original.quaternions)
            assert clip.motion.layout == original.motion.layout
            assert clip.motion.extras == original.motion.extras
            assert stored.params.far_factor == 1       # every lag at 0.01°, as made then
            fresh = clip_stored_spectra(clip, stored.params)
            assert np.array_equal(stored.band_z, fresh.band_z)
            assert np.array_equal(stored.band_zs, fresh.band_zs)
            # format 5 makes the coarse sums exactly symmetric: a code at an edge
            assert spectra_difference_deg(stored, fresh) <= PARAMS.coarse_step_deg
            assert stored.params == fresh.params and stored.joint_names == fresh.joint_names
            found = analyse_clip(clip, spectra=stored)
            assert [(f.motif, f.start) for f in found.findings] == \
                [(f.motif, f.start) for f in analyse_clip(clip).findings]
        assert {r["clip"] for r in motif_query(archive, "path_repetition")} >= {"002_01"}
        hits = phrase_query(archive, "002_01", 0, 60)
        assert hits and hits[0].clip == "002_01" and 60 <= hits[0].start < 80
        assert clip_motifs(archive, "09_06")["motifs"]
        assert archive.check().ok


def test_the_format_3_archive_opens_reads_and_queries(tmp_path):
    """Clip files whose groups keep each field as its own attribute (format 3)."""
    def check_file(f, name):
        assert "header" not in f._h5.attrs
        assert f.skeleton_format == ("asf" if name == "09_06" else "bvh")
        assert name == "09_06" or f.read_options["unit"] in ("cm", "m", "inch", "mm")
        return f.read_spectra()
    _check_an_old_archive(copy_of(FIXTURES / "archive-v3", tmp_path), 3, check_file)


def test_the_format_4_archive_opens_reads_and_queries(tmp_path):
    """Clip files whose spectrum is stored as plain codes (format 4)."""
    def check_file(f, name):
        header = json.loads(f._h5["spectra"].attrs["header"])
        assert "coding" not in header
        stored = f.read_spectra()
        assert np.array_equal(f._h5["spectra/band/z"][()], stored.band_z)  # plain codes
        return stored
    _check_an_old_archive(copy_of(FIXTURES / "archive-v4", tmp_path), 4, check_file)


def test_the_format_2_archive_opens_queries_and_gains_spectra(tmp_path):
    kept = FIXTURES / "archive-v2"
    root = copy_of(kept, tmp_path)
    (root / "tmp").mkdir(exist_ok=True)
    with Archive.open(root) as archive:
        assert sorted(c["name"] for c in archive.list_clips()) == ["002_01", "09_06"]
        for name, source in (("09_06", CMU / "09_06.amc"), ("002_01", BVH)):
            with ClipFile(archive.clip_path(name)) as f:
                assert f.version == 2 and not f.has_spectra and f.read_spectra() is None
            clip = archive.load_clip(name)
            original = bmsdb.read_clip(source)
            assert np.array_equal(clip.motion.values, original.motion.values)
            assert np.array_equal(clip.quaternions, original.quaternions)
        walk = motif_query(archive, "path_repetition")
        assert {r["clip"] for r in walk} >= {"002_01"}
        hits = phrase_query(archive, "002_01", 0, 60)       # one second of the walk: the next stride
        assert hits and hits[0].clip == "002_01" and 60 <= hits[0].start < 80
        assert clip_motifs(archive, "09_06")["motifs"]
        first = archive.check()
        assert {p.kind for p in first.problems} == {"missing-spectra"}
        assert archive.check(repair=True).ok and archive.check().ok
        for name in ("09_06", "002_01"):
            with ClipFile(archive.clip_path(name)) as f:
                assert f.version == 2 and f.has_spectra       # the root keeps its version
                stored = f.read_spectra()
            fresh = clip_stored_spectra(archive.load_clip(name))
            assert np.array_equal(stored.band_z, fresh.band_z)
            assert analyse_clip(archive.load_clip(name), spectra=stored).findings
