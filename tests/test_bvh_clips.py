"""BVH clips on real data (issue 13, "Show it works"): every shared file reads with
``bmsdb.read_clip`` where bvhio puts its joints, keeps its bones, and has the unit,
up axis and stature its README states; the mirror of both rigs passes the checks
the Acclaim mirror passes; walks show Z*'s band at half the stride; the same CMU
trial as AMC and as iClone BVH gives the same spectra; clips written as BVH (from
AMC, from BVH, by ``bmsdb mirror``) read back posing the same.

Facts: ../shared/mocap/bvh/README.md. Each file is read once (module cache); bvhio,
which takes up to 20 s over a whole file, reads copies holding only the frames
compared.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest

import bmsdb
from bmsdb.io.bvh import read_bvh
from bmsdb.io.bvh_model import document_of_clip
from bmsdb.kinematics import (global_rotations, joint_centres, mirror_permutation,
                              mirror_positions, mirror_states)
from bmsdb.poses import POSE_SLOTS, SLOT_TWINS, direction_states
from bmsdb.rotations import canonical_sign, quaternion_conjugate, quaternion_multiply
from bmsdb.spectra import bilateral_spectra, clip_gait
from conftest import FIXTURES, SHARED_CMU
from test_io_bvh import FIXTURE, SHARED_BVH, _bvhio_positions, _id, every_bvh_file

#: stature along the bones, README "Units" (metres)
STATURE_M = {"bandai": 1.46, "iclone": 1.88}
BANDAI = SHARED_BVH / "bandai"
ICLONE = SHARED_BVH / "iclone"
needs_shared_bvh = pytest.mark.skipif(not BANDAI.is_dir() or not ICLONE.is_dir(),
                                      reason=f"shared BVH folder {SHARED_BVH} is absent")


@lru_cache(maxsize=None)
def clip_of(path) -> bmsdb.Clip:
    return bmsdb.read_clip(path)


def shared(rig: str, stem: str, *values):
    """A shared file (and more values) as a parameter, skipping with a reason when
    ../shared is absent."""
    path = SHARED_BVH / rig / f"{stem}.bvh"
    return pytest.param(path, *values, id=f"{rig}/{stem}", marks=pytest.mark.skipif(
        not path.is_file(), reason=f"shared BVH file {path} is absent"))


def rig_of(path) -> str:
    return "bandai" if path.name.startswith("dataset-1") else "iclone"


def sample(n: int, count: int) -> list[int]:
    return sorted(set(np.linspace(0, n - 1, count).round().astype(int).tolist()))


def same_rotations(a: np.ndarray, b: np.ndarray) -> float:
    """Largest 1 − |a·b| over unit quaternions (q and −q are one rotation)."""
    return float(np.max(1.0 - np.abs(np.sum(a * b, axis=-1))))


# ---- 1. every file reads: bvhio's positions, bone lengths, unit, up, stature -----------
def bvhio_positions_at(path, frames, folder) -> tuple[list[str], np.ndarray]:
    """bvhio's world positions (metres) at the given frames, read from a copy of
    the file holding only those frame lines (byte for byte)."""
    lines = path.read_bytes().split(b"\n")
    motion = next(i for i, line in enumerate(lines) if line.strip() == b"MOTION")
    body = lines[motion + 3:]
    assert lines[motion + 1].startswith(b"Frames:") and lines[motion + 2].startswith(b"Frame Time")
    copy = folder / path.name
    copy.write_bytes(b"\n".join(lines[:motion + 1] + [b"Frames: %d" % len(frames),
                                                       lines[motion + 2]]
                                 + [body[f] for f in frames]) + b"\n")
    names, theirs = _bvhio_positions(copy, range(len(frames)))
    return names, theirs / 100.0  # the files are in cm


@pytest.mark.parametrize("path", every_bvh_file(), ids=_id)
def test_clip_positions_agree_with_bvhio(path, tmp_path):
    """``clip.positions`` (metres) where bvhio puts every joint, to 1e-6 m per
    metre from the origin (bvhio computes in float32; measured at most 0.8e-6 m
    per metre)."""
    clip = clip_of(path)
    frames = sample(clip.frames, 7)
    names, theirs = bvhio_positions_at(path, frames, tmp_path)
    assert names == list(clip.joint_names)
    ours = clip.positions[frames]
    tolerance = 1e-6 * np.maximum(1.0, np.linalg.norm(ours, axis=-1).max(axis=1))
    error = np.abs(ours - theirs).max(axis=(1, 2))
    assert (error <= tolerance).all(), (error.max(), (error / tolerance).max())
    # the check can fail: the neighbouring frame is centimetres off on these clips
    assert np.abs(clip.positions[[f + 1 for f in frames[:-1]]] - theirs[:-1]).max() > 0.002


@pytest.mark.parametrize("path", every_bvh_file(), ids=_id)
def test_forward_kinematics_keeps_the_bones(path):
    """|p_k − p_parent| is the joint's OFFSET length, or its position channels'
    length where it has them (Bandai: every joint), in every frame; lengths come
    from the document, not from the clip."""
    clip, doc = clip_of(path), read_bvh(path)
    expected = np.empty((doc.frames, len(doc.joints)))
    for k, (joint, cols) in enumerate(zip(doc.joints, doc.channel_columns())):
        moves = [cols.start + i for i, c in enumerate(joint.channels) if "position" in c]
        expected[:, k] = (np.linalg.norm(doc.values[:, moves], axis=1) if len(moves) == 3
                          else np.linalg.norm(joint.offset))
    expected *= 0.01
    parents = clip.skeleton.parents
    lengths = np.linalg.norm(clip.positions[:, 1:] - clip.positions[:, parents[1:]], axis=-1)
    np.testing.assert_allclose(lengths, expected[:, 1:], rtol=0, atol=1e-9)
    assert lengths.max() > 0.3   # a thigh, so lengths are metres


@pytest.mark.parametrize("path", every_bvh_file(), ids=_id)
def test_unit_up_axis_and_stature_are_the_readmes(path):
    sk = clip_of(path).skeleton
    assert sk.source_format == "bvh" and sk.unit == "cm" and sk.metres_per_unit == 0.01
    assert sk.up == "y" and np.array_equal(sk.world, np.eye(3))
    stature = STATURE_M[rig_of(path)]
    assert abs(sk.height - stature) <= 0.10 * stature, sk.height
    assert sk.rig == {"bandai": "Bandai-Namco", "iclone": "iClone CC"}[rig_of(path)]


# ---- 2. the mirror -----------------------------------------------------------------------
MIRROR_FILES = [shared("bandai", "dataset-1_walk_normal_001"),
                shared("bandai", "dataset-1_dance-short_normal_001"),
                shared("bandai", "dataset-1_walk-left_angry_001"),
                FIXTURE, shared("iclone", "006_02")]     # both iClone root layouts


@pytest.mark.parametrize("path", MIRROR_FILES, ids=_id)
def test_mirror_forward_kinematics_is_the_mirrored_positions(path):
    """Within the rest pose's own left/right asymmetry along each chain
    (``chain_asymmetry``); Bandai's right side is its left exactly (1e-9 m)."""
    clip = clip_of(path)
    sk = clip.skeleton
    mirror = clip.mirrored()
    error = np.linalg.norm(mirror.positions - mirror_positions(sk, clip.positions), axis=-1)
    assert (error <= sk.chain_asymmetry()[None] + 1e-9).all()
    if rig_of(path) == "bandai":
        assert error.max() <= 1e-9
    # it can fail: the positions themselves are not their own mirror
    assert np.linalg.norm(clip.positions - mirror_positions(sk, clip.positions),
                          axis=-1).max() > 0.05


@pytest.mark.parametrize("path", MIRROR_FILES, ids=_id)
def test_mirror_twice_is_the_identity(path):
    """Compared as rotations (Euler angles may wrap by 360°) and translations."""
    clip = clip_of(path)
    twice = clip.mirrored().mirrored()
    assert same_rotations(twice.quaternions, clip.quaternions) <= 1e-12
    np.testing.assert_allclose(twice.translation, clip.translation, rtol=0, atol=1e-12)
    if clip.joint_offsets is not None:
        np.testing.assert_allclose(twice.joint_offsets, clip.joint_offsets, rtol=0, atol=1e-12)
    np.testing.assert_allclose(twice.positions, clip.positions, rtol=0, atol=1e-9)


@pytest.mark.parametrize("path", MIRROR_FILES, ids=_id)
def test_the_mirrored_clip_is_the_mirror_of_the_states(path):
    """Z*(clip, mirror(clip)) has diagonal 1 with the paper joint set by role; the
    mirrored clip's states are the clip's mirrored states; its poses on the
    cross-rig footing are the mirrored poses."""
    clip = clip_of(path)
    mirror = clip.mirrored()
    states, names = clip.states()
    mirrored_states, names_m = mirror.states()
    roles = {"bandai": 13, "iclone": 15}[rig_of(path)]     # Bandai lacks two spine roles
    assert names == names_m and len(names) == roles
    assert names[0] == clip.skeleton.roles["root"] == {"bandai": "Hips",
                                                       "iclone": "CC_Base_Hip"}[rig_of(path)]
    twins = mirror_permutation(clip.skeleton, names)
    z, zs = bilateral_spectra(states, mirrored_states, twins=twins)
    np.testing.assert_allclose(np.diag(zs), 1.0, rtol=0, atol=1e-12)
    assert np.diag(z).min() < 0.99                          # the mirror is another pose
    expected, _ = clip.mirrored_states()
    assert same_rotations(mirrored_states, expected) <= 1e-12
    poses = direction_states(clip)
    assert same_rotations(direction_states(mirror), mirror_states(poses, SLOT_TWINS)) <= 1e-12


# ---- 3. walks: Z*'s band at half the stride ----------------------------------------------
#: README "Facts checked": stride T in frames (None: not listed), and whether Z* is
#: clearly above Z at the band
WALKS = [shared("bandai", "dataset-1_walk_normal_001", 32.5, True),
         shared("bandai", "dataset-1_walk_happy_001", 30.6, True),
         shared("bandai", "dataset-1_walk_tired_002", 32.2, True),
         shared("bandai", "dataset-1_walk-back_giant_001", 39.7, True),
         shared("bandai", "dataset-1_walk-left_angry_001", None, False),
         pytest.param(FIXTURE, 66.2, True, id=_id(FIXTURE))]


@pytest.mark.parametrize("path,stride,clean", WALKS)
def test_walks_have_the_anti_phase_band_at_half_the_stride(path, stride, clean):
    """Heading-free, paper joint set by role. The band may sit at 2.5 strides
    (walk_tired_002) on these short clips: the phase, lag/stride mod 1, is 0.5.
    walk-left_angry_001 has its band at 0.5 but Z* about equal to Z (README)."""
    gait = clip_gait(clip_of(path))
    assert gait.stride is not None and gait.mirror_lag is not None
    if stride is not None:
        assert gait.stride == pytest.approx(stride, rel=0.02)
    assert abs(gait.mirror_ratio % 1.0 - 0.5) <= 0.02, gait.to_dict()
    lag = int(round(gait.mirror_lag))
    if clean:
        assert gait.profiles.zs[lag] > gait.profiles.z[lag] + 0.005
    # the band is a feature of the lag: at a whole stride Z* is below Z
    whole = int(round(gait.stride))
    assert gait.profiles.zs[whole] < gait.profiles.z[whole]


# ---- 4. the same CMU trial as AMC and as iClone BVH --------------------------------------
@pytest.fixture(scope="module")
def trial():
    """(AMC 02_01 at the BVH's instants, iClone 002_01): BVH frame i is AMC frame 2i+1."""
    amc_path = SHARED_CMU / "02_01.amc"
    if not amc_path.is_file():
        pytest.skip(f"shared CMU file {amc_path} is absent")
    amc, bvh = bmsdb.read_clip(amc_path), clip_of(FIXTURE)
    assert (amc.fps, bvh.fps) == (120.0, 60.0) and 2 * bvh.frames + 1 == amc.frames
    return amc, bvh, 2 * np.arange(bvh.frames) + 1


def trial_spectra(clip, frames=slice(None)):
    states, names = clip.states()          # paper set by role, heading-free
    return bilateral_spectra(states[frames], twins=mirror_permutation(clip.skeleton, names))


def test_the_same_trial_on_two_rigs_gives_the_same_spectra(trial):
    """Measured: max |ΔZ| 0.00078, median 0.00017; max |ΔZ*| 0.00126, median 0.00013
    (the converter re-solved the legs, so not exactly)."""
    amc, bvh, at = trial
    assert len(amc.states()[1]) == len(bvh.states()[1]) == 15
    z_amc, zs_amc = trial_spectra(amc, at)
    z_bvh, zs_bvh = trial_spectra(bvh)
    for ours, theirs in ((z_bvh, z_amc), (zs_bvh, zs_amc)):
        delta = np.abs(ours - theirs)
        assert delta.max() <= 0.005 and np.median(delta) < 0.001, (delta.max(), np.median(delta))
    # it can fail: 1/30 s off, the spectra disagree beyond the bound
    z_late, _ = trial_spectra(amc, np.minimum(at + 4, amc.frames - 1))
    assert np.abs(z_late - z_bvh).max() > 0.005


def test_the_same_trial_on_two_rigs_has_the_same_footing(trial):
    """``direction_states`` per slot, as the angle between the two rigs' slot
    rotations. Measured mean: pelvis 3.5°, limbs 0.3–2.0°. The chest (10.8°), head
    (14.1°) and feet (8.2–8.4°) differ by a nearly constant rotation (the two rigs'
    spines, necks and feet are shaped differently at rest and the footing does not
    calibrate rest postures): after taking out each slot's mean difference they
    agree to 0.05–1.8° on average."""
    amc, bvh, at = trial
    ours, theirs = direction_states(bvh), direction_states(amc)[at]
    relative = canonical_sign(quaternion_multiply(quaternion_conjugate(theirs), ours))
    degrees = lambda q: np.degrees(2 * np.arccos(np.clip(np.abs(q[..., 0]), 0, 1)))  # noqa: E731
    mean = degrees(relative).mean(axis=0)
    offset = relative.mean(axis=0)
    offset /= np.linalg.norm(offset, axis=-1, keepdims=True)
    residual = degrees(quaternion_multiply(quaternion_conjugate(offset)[None], relative)).mean(0)
    shaped = {"chest", "head", "left_foot", "right_foot"}
    for k, slot in enumerate(POSE_SLOTS):
        if slot in shaped:
            assert mean[k] <= 15.0 and residual[k] <= 2.5, (slot, mean[k], residual[k])
        else:
            assert mean[k] <= 4.0, (slot, mean[k])
    # it can fail: against the mirrored walk (the other foot forward) the legs differ
    crossed = direction_states(amc.mirrored())[at]
    crossed = canonical_sign(quaternion_multiply(quaternion_conjugate(crossed), ours))
    assert degrees(crossed[:, POSE_SLOTS.index("left_thigh")]).mean() > 10.0


# ---- 5. export: AMC as BVH, BVH as BVH, bmsdb mirror -------------------------------------
@pytest.mark.parametrize("stem", ["07_01", "05_11", "09_06", "60_10"])
def test_amc_clips_exported_as_bvh_pose_the_same(stem, tmp_path):
    """The BVH joints sit at the AMC bones' start points and each leaf's End Site at
    its bone's end, to 1e-6 m (measured 4e-15 m); the writer writes cm. 200 frames
    of each: the written values have 17 digits, which the reader's compiled scan
    leaves to its line-by-line path (about 1 MB/s)."""
    amc = bmsdb.read_clip(FIXTURES / f"{stem}.amc")[:200]
    out = tmp_path / f"{stem}.bvh"
    amc.write(out, "bvh")
    assert out.read_bytes().startswith(b"HIERARCHY")
    bvh = bmsdb.read_clip(out, unit="cm")
    assert bmsdb.read_clip(out).skeleton.unit == "cm"          # and so is the guess
    assert bvh.joint_names == amc.joint_names and bvh.fps == amc.fps
    assert bvh.frames == amc.frames and bvh.skeleton.source_format == "bvh"
    np.testing.assert_allclose(bvh.positions, joint_centres(amc.skeleton, amc.positions),
                               rtol=0, atol=1e-6)
    leaves = [k for k, children in enumerate(bvh.skeleton.children) if not children]
    assert len(leaves) == 7           # head, fingers, thumbs and toes
    frames = global_rotations(bvh.skeleton, bvh.quaternions)[:, leaves]
    ends = bvh.positions[:, leaves] + np.einsum("nkab,kb->nka", frames,
                                                bvh.skeleton.end_sites[leaves])
    np.testing.assert_allclose(ends, amc.positions[:, leaves], rtol=0, atol=1e-6)
    # the BVH finds the AMC's roles from the names, and the two mirror alike: each
    # within its rest pose's asymmetry of the mirrored positions (up to 1.4e-5 m)
    assert bvh.skeleton.roles == amc.skeleton.roles
    apart = np.linalg.norm(bvh.mirrored().positions
                           - joint_centres(amc.skeleton, amc.mirrored().positions), axis=-1)
    bound = 2 * max(bvh.skeleton.chain_asymmetry().max(), amc.skeleton.chain_asymmetry().max())
    assert apart.max() <= bound + 1e-9
    assert trial_spectra(bvh)[1] == pytest.approx(trial_spectra(amc)[1], abs=1e-9)


ROUND_TRIP_FILES = [FIXTURE, shared("bandai", "dataset-1_walk_normal_001"),
                    shared("iclone", "006_02")]


@pytest.mark.parametrize("path", ROUND_TRIP_FILES, ids=_id)
def test_bvh_clips_written_and_read_back_are_identical(path, tmp_path):
    clip = clip_of(path)
    out = tmp_path / "again.bvh"
    clip.write(out, "bvh")
    again = bmsdb.read_clip(out)
    assert np.array_equal(again.motion.values, clip.motion.values)
    assert again.fps == clip.fps and again.joint_names == clip.joint_names
    assert np.array_equal(again.skeleton.offsets, clip.skeleton.offsets)
    assert again.skeleton.rig == clip.skeleton.rig
    assert np.array_equal(again.skeleton.reflections, clip.skeleton.reflections)
    hierarchy = lambda doc: [(j.name, j.parent, j.offset, j.channels, j.end_site)  # noqa: E731
                             for j in doc.joints]
    assert hierarchy(read_bvh(out)) == hierarchy(read_bvh(path))      # its own hierarchy


MIRROR_CLI_FILES = [FIXTURE, shared("bandai", "dataset-1_walk_normal_001")]


@pytest.mark.parametrize("path", MIRROR_CLI_FILES, ids=_id)
def test_bmsdb_mirror_writes_bvh_for_a_bvh_source(path, tmp_path, capsys):
    from bmsdb_cli.main import main
    out = tmp_path / "mirror.bvh"
    assert main(["mirror", str(path), "-o", str(out)]) == 0
    assert "mirror of" in capsys.readouterr().err
    assert out.read_bytes().startswith(b"HIERARCHY")
    written = bmsdb.read_clip(out)
    expected = clip_of(path).mirrored()
    assert written.joint_names == expected.joint_names and written.fps == expected.fps
    np.testing.assert_allclose(written.motion.values, expected.motion.values, rtol=0,
                               atol=1e-9)
    np.testing.assert_allclose(written.positions, expected.positions, rtol=0, atol=1e-9)
    assert not np.allclose(written.positions, clip_of(path).positions, atol=0.01)


def test_document_of_an_amc_clip_is_centimetres_with_zxy_channels():
    amc = bmsdb.read_clip(FIXTURES / "07_01.amc")
    doc = document_of_clip(amc)
    assert doc.joints[0].channels[:3] == ("Xposition", "Yposition", "Zposition")
    assert all(j.channels[-3:] == ("Zrotation", "Xrotation", "Yrotation") for j in doc.joints)
    femur = doc.joints[doc.joint_index("ltibia")]      # sits where lfemur ends
    assert np.linalg.norm(femur.offset) == pytest.approx(
        100 * np.linalg.norm(amc.skeleton.offsets[amc.skeleton.index["lfemur"]]))
    assert doc.frame_time == pytest.approx(1 / 120)


STATE_FILES = [shared("bandai", "dataset-1_walk_normal_001"),
               shared("iclone", "002_01"),
               pytest.param(FIXTURES / "07_01.amc", id="cmu/07_01")]


@pytest.mark.parametrize("path", STATE_FILES)
def test_a_clips_states_of_any_set_are_those_computed_for_that_set_alone(path):
    """Clip.states selects every joint set from the states of all joints (a
    joint's state does not depend on the set around it): the same bits as
    kinematics.states computing the set by itself, for every root treatment; and
    the root role's world rotation along its chain alone is global_rotations'."""
    from bmsdb.kinematics import states, world_rotation
    clip = bmsdb.read_clip(path)
    sk = clip.skeleton
    root = sk.index[sk.roles.get("root", sk.names[0])]
    assert world_rotation(sk, clip.quaternions, root).tobytes() == \
        global_rotations(sk, clip.quaternions)[:, root].tobytes()
    for joints in ("paper", "all", tuple(reversed(sk.rotating[:7]))):
        for mode in ("heading-free", "none", "full"):
            q, names = clip.states(joints, mode)
            expected, expected_names = states(sk, clip.quaternions, joints, mode)
            assert names == expected_names and q.tobytes() == expected.tobytes(), (joints, mode)
            assert not q.flags.writeable


def test_state_frames_are_kept_per_rig_read_only_and_equal_to_new_ones():
    from bmsdb import kinematics
    clip = bmsdb.read_clip(FIXTURE)
    kept = kinematics.state_frames(clip.skeleton)
    assert kept is kinematics.state_frames(bmsdb.read_clip(FIXTURE).skeleton)  # another copy
    assert not kept.flags.writeable
    assert np.array_equal(kept, kinematics._state_frames(clip.skeleton))


def _swing_one_by_one(c, d):
    """A segment's swing as direction_states computed it one segment at a time."""
    from bmsdb.poses import _half_turn_axis
    w = 1.0 + d @ c
    v = np.cross(np.broadcast_to(c, d.shape), d)
    q = np.concatenate([w[:, None], v], axis=1)
    flat = w < 1e-9
    if np.any(flat):
        q[flat] = np.concatenate([[0.0], _half_turn_axis(c)])
    return q / np.linalg.norm(q, axis=1, keepdims=True)


@pytest.mark.parametrize("path", STATE_FILES)
def test_every_segments_swing_at_once_is_each_one_by_one(path):
    """The pose states' segment swings computed together are, bit for bit, those
    computed one segment at a time with np.cross (a mirrored clip too, and a
    direction opposite its rest one, which turns about the half-turn axis)."""
    from bmsdb.poses import _rest_direction, _swings
    from bmsdb.kinematics import forward_kinematics
    clip = bmsdb.read_clip(path)
    for c in (clip, clip.mirrored()):
        centres = joint_centres(c.skeleton, forward_kinematics(c.skeleton, c.quaternions, c.translation))
        slots = [s for s in POSE_SLOTS[2:]]
        rest = np.array([_rest_direction(s) for s in slots])
        rng = np.random.default_rng(1)
        d = centres[:, rng.integers(0, centres.shape[1], len(slots))] - centres[:, :1]
        d /= np.linalg.norm(d, axis=-1, keepdims=True) + 1e-300
        d[3, 0] = -rest[0]                                  # a half turn
        ds = [np.ascontiguousarray(d[:, s]) for s in range(len(slots))]
        together = _swings(rest, d, np.stack([x @ r for x, r in zip(ds, rest)], axis=1))
        for s, (x, r) in enumerate(zip(ds, rest)):
            assert together[:, s].tobytes() == np.ascontiguousarray(_swing_one_by_one(r, x)).tobytes()
