"""The spectra layer on real CMU clips: against a pair-by-pair reference, its
identities, gait read from the spectra, tiles, errors and the CLI."""
from __future__ import annotations

import json

import numpy as np
import pytest

import bmsdb
from bmsdb import spectra as sp
from bmsdb.errors import BmsdbError, ParameterError
from bmsdb.kinematics import mirror_permutation, mirror_states, states
from bmsdb.rotations import axis_quaternion, quaternion_multiply, quaternion_to_matrix
from conftest import FIXTURES, LEVEL_WALKS, SHARED_CMU
from naive_spectra import naive_lag_profile, naive_spectra

TOL = 1e-9


@pytest.fixture(scope="module")
def walk_short(walk):
    return walk.slice(40, 120)


def test_matches_the_naive_reference_for_both_metrics(walk_short):
    q, names = walk_short.states()
    twins = mirror_permutation(walk_short.skeleton, names)
    # random q -> −q flips, so that some dot products are negative and |·| matters
    q = q * np.where(np.random.default_rng(7).random(q.shape[:2]) < 0.3, -1.0, 1.0)[..., None]
    for metric in sp.METRICS:
        ref_z, ref_zs = naive_spectra(q, q, names, metric=metric)
        z, zs = sp.bilateral_spectra(q, twins=twins, metric=metric)
        np.testing.assert_allclose(z, ref_z, rtol=0, atol=TOL)
        np.testing.assert_allclose(zs, ref_zs, rtol=0, atol=TOL)
        np.testing.assert_allclose(sp.similarity(q, metric=metric), ref_z, rtol=0, atol=TOL)
        np.testing.assert_allclose(sp.anti_similarity(q, twins=twins, metric=metric), ref_zs,
                                   rtol=0, atol=TOL)
    # the reference is not trivially equal to anything: the metrics really differ
    assert np.abs(naive_spectra(q, q, names, metric="paper")[0]
                  - naive_spectra(q, q, names, metric="chordal")[0]).max() > 1e-3


@pytest.mark.parametrize("joints, root", [("all", "heading-free"), ("spine", "heading-free"),
                                          ("legs", "full"), ("arms", "none"),
                                          ("paper", "none")])
def test_matches_the_naive_reference_with_weights_and_joint_sets(dance, joints, root):
    clip = dance.slice(200, 260)
    rng = np.random.default_rng(len(joints))
    q, names = clip.states(joints, root)
    weights = rng.uniform(0.1, 3.0, len(names))
    for metric in sp.METRICS:
        s = sp.clip_spectra(clip, metric=metric, joints=joints, root=root, weights=weights)
        ref_z, ref_zs = naive_spectra(q, q, names, weights, metric)
        np.testing.assert_allclose(s.Z, ref_z, rtol=0, atol=TOL)
        np.testing.assert_allclose(s.Zs, ref_zs, rtol=0, atol=TOL)


def test_weights_by_joint_name(walk_short):
    q, names = walk_short.states()
    by_name = sp.clip_spectra(walk_short, weights={"root": 4.0, "lhumerus": 0.0})
    as_list = [4.0 if n == "root" else 0.0 if n == "lhumerus" else 1.0 for n in names]
    ref_z, ref_zs = naive_spectra(q, q, names, as_list)
    np.testing.assert_allclose(by_name.Z, ref_z, rtol=0, atol=TOL)
    np.testing.assert_allclose(by_name.Zs, ref_zs, rtol=0, atol=TOL)


def test_cross_spectra_match_the_naive_reference(walk, run_clip):
    a, b = walk.slice(0, 70), run_clip.slice(20, 75)
    qa, names = a.states()
    qb, _ = b.states()
    for metric in sp.METRICS:
        s = sp.clip_spectra(a, b, metric=metric)
        ref_z, ref_zs = naive_spectra(qa, qb, names, metric=metric)
        assert s.Z.shape == (70, 55)
        np.testing.assert_allclose(s.Z, ref_z, rtol=0, atol=TOL)
        np.testing.assert_allclose(s.Zs, ref_zs, rtol=0, atol=TOL)


def test_float32_agrees_with_float64(walk):
    q, names = walk.states()
    twins = mirror_permutation(walk.skeleton, names)
    for metric in sp.METRICS:
        z64, zs64 = sp.bilateral_spectra(q, twins=twins, metric=metric)
        z32, zs32 = sp.bilateral_spectra(q, twins=twins, metric=metric, dtype=np.float32)
        assert z32.dtype == np.float32
        assert np.abs(z32 - z64).max() < 2e-6 and np.abs(zs32 - zs64).max() < 2e-6


# ---- identities -------------------------------------------------------------------

def test_z_is_symmetric_with_unit_diagonal_and_zs_symmetric_with_paired_weights(walk):
    for metric in sp.METRICS:
        s = sp.clip_spectra(walk, metric=metric)
        np.testing.assert_allclose(s.Z, s.Z.T, rtol=0, atol=1e-12)
        np.testing.assert_allclose(np.diag(s.Z), 1.0, rtol=0, atol=1e-12)
        np.testing.assert_allclose(s.Zs, s.Zs.T, rtol=0, atol=1e-12)
        # a walk is not symmetric at any moment: Z* has no unit diagonal
        assert np.diag(s.Zs).max() < 0.995
    # unequal twin weights break the symmetry of Z* (and only of Z*)
    lopsided = sp.clip_spectra(walk, weights={"lfemur": 5.0, "lhumerus": 3.0})
    np.testing.assert_allclose(lopsided.Z, lopsided.Z.T, rtol=0, atol=1e-12)
    assert np.abs(lopsided.Zs - lopsided.Zs.T).max() > 1e-3


def test_zs_against_the_mirror_clip_is_z(walk):
    """Z*(clip, mirror(clip)) has a unit diagonal; in fact it is Z itself."""
    mirrored = walk.mirrored()
    for root in ("heading-free", "full"):
        s = sp.clip_spectra(walk, mirrored, root=root)
        np.testing.assert_allclose(np.diag(s.Zs), 1.0, rtol=0, atol=1e-12)
        np.testing.assert_allclose(s.Zs, sp.clip_spectra(walk, root=root).Z, rtol=0, atol=1e-12)


def test_z_ignores_quaternion_signs(walk_short):
    q, names = walk_short.states()
    twins = mirror_permutation(walk_short.skeleton, names)
    flips = np.where(np.random.default_rng(3).random(q.shape[:2]) < 0.5, -1.0, 1.0)
    flipped = q * flips[..., None]
    assert np.abs(flipped - q).max() > 1.0
    for metric in sp.METRICS:
        z, zs = sp.bilateral_spectra(q, twins=twins, metric=metric)
        zf, zsf = sp.bilateral_spectra(flipped, twins=twins, metric=metric)
        np.testing.assert_allclose(zf, z, rtol=0, atol=1e-12)
        np.testing.assert_allclose(zsf, zs, rtol=0, atol=1e-12)


def test_chordal_is_the_frobenius_distance_of_rotation_matrices(dance):
    q, names = dance.slice(300, 340).states()
    weights = np.linspace(0.5, 2.0, len(names))
    r = quaternion_to_matrix(q)  # (N, J, 3, 3)
    n = len(q)
    expected = np.empty((n, n))
    for i in range(n):
        per_joint = ((r[i][None] - r) ** 2).sum(axis=(2, 3)) / 8.0  # (N, J)
        expected[i] = 1.0 - per_joint @ weights / weights.sum()
    z = sp.similarity(q, metric="chordal", weights=weights)
    np.testing.assert_allclose(z, expected, rtol=0, atol=TOL)


def _turned(clip, degrees):
    """Local quaternions of the clip with the whole motion turned about +Y."""
    local = clip.quaternions.copy()
    turn = axis_quaternion("y", np.radians(degrees))
    local[:, 0] = quaternion_multiply(turn, local[:, 0])
    return local


def test_heading_free_spectra_do_not_change_when_the_clip_is_turned(walk):
    skel = walk.skeleton
    for root in ("heading-free", "full"):
        q, names = states(skel, walk.quaternions, "paper", root)
        qt, _ = states(skel, _turned(walk, 70.0), "paper", root)
        twins = mirror_permutation(skel, names)
        z, zs = sp.bilateral_spectra(q, twins=twins)
        zt, zst = sp.bilateral_spectra(qt, twins=twins)
        np.testing.assert_allclose(zt, z, rtol=0, atol=1e-12)  # Z: either way
        if root == "heading-free":
            np.testing.assert_allclose(zst, zs, rtol=0, atol=1e-12)
        else:  # the mirror through x = 0 sees the new facing
            assert np.abs(zst - zs).max() > 1e-3


# ---- embedding, equivalent angle -----------------------------------------------------

def test_embedding_products_are_the_chordal_spectrum_and_the_mirror_is_a_signed_permutation(walk):
    q, names = walk.slice(0, 90).states()
    twins = mirror_permutation(walk.skeleton, names)
    weights = np.array([2.0 if n.startswith(("l", "r")) and n != "root" else 1.0
                        for n in names])  # paired joints equal, others not
    e = sp.embed(q, weights)
    assert e.shape == (90, 10 * len(names))
    np.testing.assert_allclose(e @ e.T, sp.similarity(q, metric="chordal", weights=weights),
                               rtol=0, atol=1e-12)
    index, sign = sp.mirror_embedding_permutation(twins, weights)
    em = sp.embed(mirror_states(q, twins), weights)
    np.testing.assert_allclose(em, sign * e[:, index], rtol=0, atol=1e-15)
    np.testing.assert_allclose(e @ em.T, sp.anti_similarity(q, twins=twins, metric="chordal",
                                                            weights=weights), rtol=0, atol=1e-12)
    np.testing.assert_allclose(sp.embed(-q, weights), e, rtol=0, atol=0)
    with pytest.raises(ParameterError, match="equal weights"):
        sp.mirror_embedding_permutation(twins, np.arange(1.0, len(names) + 1))


def test_equivalent_angle_is_the_angle_of_one_turned_joint():
    theta = np.array([0.0, 1.0, 10.0, 45.0, 90.0, 179.0])
    q = np.zeros((1, 1, 4))
    q[..., 0] = 1.0
    p = axis_quaternion("x", np.radians(theta))[:, None, :]
    for metric in sp.METRICS:
        z = sp.similarity(q, p, metric=metric)[0]
        np.testing.assert_allclose(sp.angle_degrees(z, metric), theta, atol=1e-6)
        np.testing.assert_allclose(sp.distance_from_angle(theta, metric), 1.0 - z, atol=1e-12)
        np.testing.assert_allclose(sp.equivalent_angle(sp.distance_from_angle(theta, metric),
                                                       metric), theta, atol=1e-6)
    assert abs(sp.angle_degrees(0.99) - 16.2) < 0.05


# ---- tiles and reductions -------------------------------------------------------------

def test_tiles_give_the_direct_values(walk):
    q, names = walk.states()
    twins = mirror_permutation(walk.skeleton, names)
    for metric in sp.METRICS:
        z, zs = sp.bilateral_spectra(q, twins=twins, metric=metric)
        zt, zst = np.full_like(z, np.nan), np.full_like(zs, np.nan)
        for t in sp.spectrum_tiles(q, twins=twins, metric=metric, tile=37, dtype=np.float64):
            assert t.Z.shape[0] <= 37 and t.Z.shape[1] <= 37
            zt[t.rows, t.cols], zst[t.rows, t.cols] = t.Z, t.Zs
        np.testing.assert_allclose(zt, z, rtol=0, atol=1e-13)
        np.testing.assert_allclose(zst, zs, rtol=0, atol=1e-13)


def test_block_means_of_tiles_are_the_block_means_of_the_matrix(walk, run_clip):
    qa, names = walk.states()            # 316 frames
    qb, _ = run_clip.states()            # 141 frames
    twins = mirror_permutation(walk.skeleton, names)
    z, zs = sp.bilateral_spectra(qa, qb, twins=twins)
    block = 7
    zb, zsb = sp.block_mean_spectra(qa, qb, twins=twins, block=block, tile=50,
                                    dtype=np.float64)
    assert zb.shape == (-(-316 // block), -(-141 // block))
    for (bi, bj) in [(0, 0), (3, 5), (45, 20), (45, 0), (10, 20)]:
        rows, cols = slice(bi * block, (bi + 1) * block), slice(bj * block, (bj + 1) * block)
        assert zb[bi, bj] == pytest.approx(z[rows, cols].mean(), abs=1e-12)
        assert zsb[bi, bj] == pytest.approx(zs[rows, cols].mean(), abs=1e-12)


def test_lag_profiles_from_states_match_the_matrix_and_the_reference(walk, dance):
    for clip in (walk, dance.slice(0, 200)):
        q, names = clip.states()
        twins = mirror_permutation(clip.skeleton, names)
        z, zs = sp.bilateral_spectra(q, twins=twins)
        weights = np.linspace(1.0, 2.0, len(names))  # unequal twins: Z* not symmetric
        zw, zsw = sp.bilateral_spectra(q, twins=twins, weights=weights)
        prof = sp.lag_profiles(q, twins=twins, weights=weights, max_lag=90)
        for k in (0, 1, 17, 90):
            assert prof.z[k] == pytest.approx(naive_lag_profile(zw, k), abs=1e-12)
            assert prof.zs[k] == pytest.approx(naive_lag_profile(zsw, k), abs=1e-12)
        np.testing.assert_allclose(sp.lag_profile(z, 90), sp.lag_profiles(q).z[:91], atol=1e-12)
        np.testing.assert_allclose(sp.lag_profile(zs), [naive_lag_profile(zs, k)
                                                        for k in range(len(q))], atol=1e-12)


# ---- gait, rapidity, stillness -----------------------------------------------------------

def _channel(clip, bone, dof):
    col = 0
    for name, dofs in clip.motion.layout:
        if name == bone:
            return clip.motion.values[:, col + dofs.index(dof)]
        col += len(dofs)
    raise KeyError(bone)


def _hip_flexion_period(clip) -> int:
    """An independent stride: the autocorrelation peak of the left hip's flexion
    channel (AMC lfemur rx), searched over 0.6–N/2 s."""
    f = _channel(clip, "lfemur", "rx")
    f = f - f.mean()
    n = f.size
    ac = np.array([f[: n - k] @ f[k:] / n for k in range(n // 2 + 1)])
    lo = int(0.6 * clip.fps)
    return lo + int(np.argmax(ac[lo:]))


@pytest.mark.parametrize("name", LEVEL_WALKS)
def test_level_walks_stride_and_the_half_stride_mirror_band(shared_cmu, name):
    clip = bmsdb.read_clip(shared_cmu / f"{name}.amc")
    gait = sp.clip_gait(clip)
    assert gait.stride is not None and gait.mirror_lag is not None
    assert 0.8 < gait.stride_s < 1.7, gait.to_dict()
    assert abs(gait.stride / _hip_flexion_period(clip) - 1.0) < 0.06
    assert 0.45 <= gait.mirror_ratio <= 0.55, gait.to_dict()
    # the profile itself: Z peaks at T, Z* at T/2, and Z* there beats Z* on the axis
    t, half = int(round(gait.stride)), int(round(gait.mirror_lag))
    assert gait.profiles.z[t] > gait.profiles.z[half]
    assert gait.profiles.zs[half] > gait.profiles.zs[0]


def test_no_stride_in_a_clip_that_does_not_repeat():
    profile = np.linspace(1.0, 0.9, 50)  # falls monotonically: nothing comes back
    assert sp.stride_period(profile) is None
    assert sp.strongest_band(profile) is None


def test_rapidity_is_the_frame_to_frame_distance_times_fps(walk):
    q, _ = walk.states()
    step = sp.frame_distances(q[1:], q[:-1])
    r = sp.rapidity(q, walk.fps)  # paper eq. 17: D per second
    assert r.shape == (walk.frames,)
    np.testing.assert_allclose(r[1:], step * walk.fps, rtol=1e-12)
    assert r[0] == r[1]
    deg = sp.rapidity(q, walk.fps, unit="deg/s")
    np.testing.assert_allclose(deg[1:], sp.equivalent_angle(step) * walk.fps, rtol=1e-12)
    assert 50 < np.median(deg) < 200  # a walk turns the body ~100°/s
    np.testing.assert_allclose(sp.clip_rapidity(walk, unit="deg/s"), deg)
    np.testing.assert_allclose(sp.rapidity(q[::2], walk.fps / 2), sp.rapidity(q[::2], 60.0))


def test_stillness_of_a_held_pose_and_none_in_a_walk(walk):
    q, _ = walk.states()
    assert sp.stillness_intervals(q, walk.fps).shape == (0, 2)
    held = q.copy()
    held[100:220] = q[100]  # a pose held for one second
    intervals = sp.stillness_intervals(held, walk.fps)
    assert intervals.shape == (1, 2)
    start, stop = intervals[0]
    assert abs(start - 101) <= 6 and abs(stop - 220) <= 6
    # shorter than min_duration: not stillness
    assert len(sp.stillness_intervals(held, walk.fps, min_duration=1.5)) == 0


def test_the_end_of_131_04_is_still(shared_cmu):
    clip = bmsdb.read_clip(shared_cmu / "131_04.amc")  # "Start Hop Stop": ends at rest
    intervals = sp.clip_stillness(clip)
    assert len(intervals) >= 1
    assert intervals[-1][1] >= clip.frames - 2
    assert intervals[-1][1] - intervals[-1][0] > 0.5 * clip.fps
    # the hop in the middle is not still
    middle = clip.frames // 2
    assert not any(a <= middle < b for a, b in intervals)


# ---- errors ----------------------------------------------------------------------------------

def test_bad_parameters_raise_clear_errors(walk, walk_short):
    q, names = walk_short.states()
    twins = mirror_permutation(walk.skeleton, names)
    cases = [
        (lambda: sp.clip_spectra(walk_short, joints="elbows"), "unknown joint set 'elbows'"),
        (lambda: sp.similarity(q, weights=np.ones(3)), "one number per joint"),
        (lambda: sp.similarity(q, weights=-np.ones(len(names))), "not be negative"),
        (lambda: sp.similarity(q, weights=np.zeros(len(names))), "sum to zero"),
        (lambda: sp.clip_spectra(walk_short, weights={"tail": 1.0}), "not in the set: tail"),
        (lambda: sp.similarity(q, metric="cosine"), "unknown metric 'cosine'"),
        (lambda: sp.similarity(q, q[:, :5]), "different joint counts"),
        (lambda: sp.similarity(q[..., :3]), "shape"),
        (lambda: sp.anti_similarity(q, twins=None), "mirror permutation"),
        (lambda: sp.anti_similarity(q, twins=np.zeros(len(names), int)), "involution"),
        (lambda: sp.clip_spectra(walk_short, root="sideways"), "unknown root mode"),
        (lambda: sp.clip_spectra(walk, max_values=1000), "in tiles"),
        (lambda: sp.rapidity(q, 0.0), "frame rate"),
        (lambda: list(sp.spectrum_tiles(q, tile=0)), "tile"),
        (lambda: sp.clip_spectra(walk_short, joints=["lfemur"]), "twin"),
    ]
    for call, message in cases:
        with pytest.raises(BmsdbError, match=message):
            call()
    nan = q.copy()
    nan[3, 2, 1] = np.nan
    with pytest.raises(ParameterError, match="NaN"):
        sp.similarity(nan)


def test_two_clips_with_different_joint_sets_are_refused(walk_short, dance):
    """A skeleton whose ltoes does not rotate resolves 'all' to other joints."""
    skel = dance.skeleton
    channels = tuple(() if n == "ltoes" else c for n, c in zip(skel.names, skel.channels))
    other = bmsdb.Clip("stiff-toes", skel.replace(channels=channels),
                       dance.slice(0, 50).motion, dance.fps)
    with pytest.raises(ParameterError, match="different joint sets.*ltoes"):
        sp.clip_spectra(walk_short, other, joints="all")
    sp.clip_spectra(walk_short, other, joints="paper")  # the paper's 15 are in both


# ---- the CLI -----------------------------------------------------------------------------------

def test_cli_writes_the_picture_and_the_arrays(tmp_path, capsys, walk):
    from bmsdb_cli.main import main
    from PIL import Image

    png, npz = tmp_path / "walk.png", tmp_path / "walk.npz"
    code = main(["spectrum", str(FIXTURES / "07_01.amc"), "-o", str(png), "--npz", str(npz),
                 "--metric", "chordal", "--joints", "legs", "--json"])
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["frames"] == 316 and summary["metric"] == "chordal"
    with np.load(npz) as data:
        expected = sp.clip_spectra(walk, metric="chordal", joints="legs")
        np.testing.assert_allclose(data["Z"], expected.Z, rtol=0, atol=1e-12)
        np.testing.assert_allclose(data["Zs"], expected.Zs, rtol=0, atol=1e-12)
        assert float(data["fps"]) == 120.0 and int(data["frames"]) == 316
        assert str(data["metric"]) == "chordal" and str(data["joints"]) == "legs"
        assert str(data["root"]) == "heading-free" and len(data["joint_names"]) == 8
        assert "vs" not in data.files
    with Image.open(png) as im:
        meta = json.loads(im.text["bmsdb"])
        assert im.format == "PNG" and meta["metric"] == "chordal" and meta["frames"] == 316
        assert "theta_max_deg" in meta["contrast"]


def test_cli_cross_spectrum_and_errors(tmp_path, capsys):
    from bmsdb_cli.main import main

    out = tmp_path / "cross.png"
    assert main(["spectrum", str(FIXTURES / "07_01.amc"), "--vs", str(FIXTURES / "09_06.amc"),
                 "-o", str(out), "--npz", str(tmp_path / "x.npz")]) == 0
    with np.load(tmp_path / "x.npz") as data:
        assert data["Z"].shape == (316, 141) and str(data["vs"]) == "09_06"
    capsys.readouterr()
    for argv, message in [
        (["--joints", "elbows"], "unknown joint set"),
        (["--root", "sideways"], "unknown root mode"),
        (["--vs", str(FIXTURES / "09_06.amc"), "--view", "triangle"], "triangle view"),
        (["--theta-max", "-5"], "theta_max"),
    ]:
        code = main(["spectrum", str(FIXTURES / "07_01.amc"), "-o", str(out), *argv])
        err = capsys.readouterr().err.strip()
        assert code != 0 and err.count("\n") == 0 and message in err, err
    assert main(["spectrum", str(tmp_path / "missing.amc"), "-o", str(out)]) != 0
    assert "missing.amc" in capsys.readouterr().err


def test_the_column_kernels_equal_the_paper_similarity(walk):
    """The kernels a phrase query uses (columns in parallel blocks, or in one
    thread) give the float32 paper similarity of the naive reference, odd sizes
    included (a lone last row, a column block cut short) and sign flips."""
    from bmsdb.spectra import kernels
    q, names = walk.states()
    q = q * np.where(np.random.default_rng(3).random(q.shape[:2]) < 0.3, -1.0, 1.0)[..., None]
    a, b = q[:7].astype(np.float32), q[: 1024 + 37].astype(np.float32)
    columns = np.ascontiguousarray(b.transpose(1, 2, 0))
    w = np.full(q.shape[1], 1.0 / q.shape[1], np.float32)
    want = naive_spectra(a, b, names, metric="paper")[0]
    for kernel in (kernels.paper_similarity_by_columns, kernels.paper_similarity_few_columns):
        out = np.empty((a.shape[0], b.shape[0]), np.float32)
        kernel(a, columns, w, out)
        np.testing.assert_allclose(out, want, rtol=0, atol=2e-6)
