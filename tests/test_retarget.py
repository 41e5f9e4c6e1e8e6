"""Retargeting (bmsdb/retarget.py) checked by physical facts on real clips: on
a rig with every channel the segments point exactly where the source's do and
the bones keep their lengths; on CMU's hinged knees and elbows nearly so; the
same CMU trial as AMC, put on the iClone rig, agrees with the iClone BVH of it
as well as the AMC itself does; the mirror commutes with retargeting."""
from __future__ import annotations

import numpy as np
import pytest

import bmsdb
from bmsdb.clip import Clip
from bmsdb.errors import SkeletonError
from bmsdb.kinematics import joint_centres
from bmsdb.poses import POSE_SLOTS, direction_states
from bmsdb.retarget import SEGMENTS, retarget
from conftest import FIXTURES, ROOT, SHARED_CMU

ICLONE = FIXTURES.parent / "bvh" / "002_01.bvh"        # CMU 02_01 converted by iClone, 60 fps
BANDAI = ROOT.parent / "shared" / "mocap" / "bvh" / "bandai" / "dataset-1_walk_normal_001.bvh"
AMC_02_01 = SHARED_CMU / "02_01.amc"


@pytest.fixture(scope="module")
def iclone():
    return bmsdb.read_clip(ICLONE)


@pytest.fixture(scope="module")
def amc():
    if not AMC_02_01.is_file():
        pytest.skip("the shared CMU clip 02_01 is absent")
    return bmsdb.read_clip(AMC_02_01)


def centres(clip) -> dict[str, np.ndarray]:
    at = joint_centres(clip.skeleton, clip.positions)
    return {role: at[:, clip.skeleton.index[j]] for role, j in clip.skeleton.roles.items()}


def segment_errors(a, b, every_a: int = 1) -> dict[str, float]:
    """Mean angle (degrees) between the segments of clips a (frames ::every_a) and b."""
    ca, cb = centres(a), centres(b)
    out, aimed = {}, set()
    for role, towards in SEGMENTS:  # each joint aims at the first segment both rigs have
        if role not in aimed and all(r in ca and r in cb for r in (role, towards)):
            aimed.add(role)
            da = ca[towards][::every_a] - ca[role][::every_a]
            db = cb[towards] - cb[role]
            n = min(len(da), len(db))
            da, db = da[:n], db[:n]
            cos = np.sum(da * db, 1) / np.linalg.norm(da, axis=1) / np.linalg.norm(db, axis=1)
            out[f"{role}->{towards}"] = float(np.degrees(np.arccos(np.clip(cos, -1, 1))).mean())
    return out


def slot_angles(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    n = min(len(a), len(b))
    dots = np.clip(np.abs(np.sum(a[:n] * b[:n], axis=-1)), 0.0, 1.0)
    return np.degrees(2 * np.arccos(dots)).mean(axis=0)


def test_on_its_own_rig_every_segment_points_as_before_and_the_root_travels_the_same(iclone):
    again = retarget(iclone, iclone.skeleton)
    assert again.frames == iclone.frames and again.fps == iclone.fps
    errors = segment_errors(iclone, again)
    assert len(errors) >= 12 and max(errors.values()) < 1e-6, errors
    np.testing.assert_allclose(centres(again)["root"], centres(iclone)["root"], atol=1e-9)


def test_bones_keep_the_target_rigs_lengths(iclone, amc):
    on_cmu = retarget(iclone, amc.skeleton, fps=amc.fps)
    sk = on_cmu.skeleton
    pos = on_cmu.positions
    for k in range(1, len(sk.names)):
        length = np.linalg.norm(pos[:, k] - pos[:, sk.parents[k]], axis=1)
        np.testing.assert_allclose(length, np.linalg.norm(sk.offsets[k]), atol=1e-9)


def test_on_cmus_hinged_knees_and_elbows_the_segments_still_point_as_the_sources(iclone, amc):
    on_cmu = retarget(iclone, amc.skeleton, fps=120.0)
    assert on_cmu.frames == 2 * (iclone.frames - 1) + 1
    errors = segment_errors(on_cmu, iclone, every_a=2)  # retargeted frame 2i is BVH frame i
    feet = {k: v for k, v in errors.items() if "toes" in k}
    rest = {k: v for k, v in errors.items() if "toes" not in k}
    assert max(rest.values()) < 0.3, rest        # knees and elbows turn about one axis
    assert max(feet.values()) < 1.5, feet        # an Acclaim foot has two of three turns


def test_the_same_trial_put_on_the_iclone_rig_agrees_with_the_iclone_conversion(iclone, amc):
    """BVH frame i is AMC frame 2i + 1: at 60 fps the retargeted frame i is AMC
    frame 2i, so compare it with BVH frame i − 1/2 by averaging neighbours."""
    on_iclone = retarget(amc, iclone.skeleton, fps=iclone.fps)
    native = slot_angles(direction_states(amc)[1::2], direction_states(iclone))
    ours = direction_states(on_iclone)
    between = slot_angles(ours, direction_states(amc)[::2])
    against_bvh = slot_angles(ours[1:], direction_states(iclone))
    limbs = [k for k, s in enumerate(POSE_SLOTS) if s.endswith(("thigh", "shin", "arm"))]
    # where the segments point is kept (the chest and the feet's toes are placed
    # by each rig's own rest posture, and a CMU foot's roll is not seen)
    assert between[limbs].max() < 0.5, dict(zip(POSE_SLOTS, between.round(2)))
    assert between.max() < 3.0, dict(zip(POSE_SLOTS, between.round(2)))
    # and so the retargeted clip is as near the iClone BVH as the AMC itself is
    assert np.all(against_bvh < native + 2.5), (against_bvh.round(2), native.round(2))


def test_the_mirror_commutes_with_retargeting(iclone, amc):
    a = direction_states(retarget(amc.mirrored(), iclone.skeleton, fps=iclone.fps))
    b = direction_states(retarget(amc, iclone.skeleton, fps=iclone.fps).mirrored())
    angles = slot_angles(a, b)
    limbs = [k for k, s in enumerate(POSE_SLOTS) if s.endswith(("thigh", "shin", "arm"))]
    assert angles[limbs].max() < 0.5, dict(zip(POSE_SLOTS, angles.round(2)))
    # the chest within the iClone rest pose's own asymmetry (the footing is read on
    # the rig made symmetric, the retargeted clip is posed on the rig as it is)
    assert angles.max() < 4.0, dict(zip(POSE_SLOTS, angles.round(2)))
    # while a clip and its mirror differ (the test could fail)
    assert slot_angles(a, direction_states(retarget(amc, iclone.skeleton,
                                                    fps=iclone.fps))).max() > 10


@pytest.mark.skipif(not BANDAI.is_file(), reason="the shared Bandai-Namco files are absent")
def test_a_bandai_namco_walk_goes_onto_cmu_and_iclone_rigs(iclone, amc):
    walk = bmsdb.read_clip(BANDAI)
    for target in (amc.skeleton, iclone.skeleton):
        moved = retarget(walk, target, fps=walk.fps)
        errors = segment_errors(moved, walk)
        limbs = {k: v for k, v in errors.items() if "toes" not in k and "spine" not in k}
        assert len(limbs) >= 9 and max(limbs.values()) < 0.5, (target.rig, errors)
        # a walk stays a walk: the root covers the same ground, scaled by the legs
        travelled, source = (np.linalg.norm(np.diff(centres(c)["root"][:, [0, 2]], axis=0),
                                            axis=1).sum() for c in (moved, walk))
        assert source > 1.0  # metres: the take walks
        assert 0.5 < travelled / source < 2.0


def test_a_rig_without_hips_or_chest_cannot_be_retargeted_and_says_what_to_name(iclone, amc):
    sk = iclone.skeleton
    bare = Clip("bare", sk.replace(roles={r: j for r, j in sk.roles.items()
                                          if r not in ("left_hip", "chest")}),
                iclone.motion, iclone.fps)
    with pytest.raises(SkeletonError, match="lacks the roles chest, left_hip.*rig file"):
        retarget(bare, amc.skeleton)
    with pytest.raises(SkeletonError, match="target rig lacks the roles chest, left_hip"):
        retarget(amc, bare.skeleton)
