"""Rigs: twins, roles, reflections and rig files, on the real CMU, Bandai-Namco and
iClone skeletons (facts: ../shared/mocap/bvh/README.md) and on the naming schemes
of other tools. The mirror is checked against a slow reference in
tests/naive_mirror.py (its own BVH reader and forward kinematics)."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

import bmsdb
import naive_mirror as nm
from bmsdb import rig
from bmsdb.errors import ParameterError, ParseError, SkeletonError
from conftest import CMU_JOINT_SETS, FIXTURES, ROOT, SHARED_CMU

SHARED_BVH = Path(os.environ.get("BMSDB_SHARED_BVH", ROOT.parent / "shared" / "mocap" / "bvh"))
BANDAI = sorted((SHARED_BVH / "bandai").glob("*.bvh"))
ICLONE = sorted((SHARED_BVH / "iclone").glob("*.bvh"))
needs_bvh = pytest.mark.skipif(not BANDAI or not ICLONE,
                               reason=f"shared BVH folder {SHARED_BVH} is absent")
S_W = np.diag([-1.0, 1.0, 1.0])


def _asf_files():
    shared = sorted(SHARED_CMU.glob("*.asf")) if SHARED_CMU.is_dir() else []
    return shared or sorted(FIXTURES.glob("*.asf"))


def cmu_arrays(path):
    """An ASF skeleton as the neutral model: joint k sits where its parent bone
    ends, so its offset is the parent bone's vector and its end site its own."""
    sk = bmsdb.read_asf(path)
    offsets = np.zeros((len(sk.names), 3))
    for k in range(1, len(sk.names)):
        offsets[k] = sk.offsets[sk.parents[k]]
    return sk, list(sk.names), sk.parents, offsets, sk.offsets.copy()


def bvh_arrays(path):
    b = nm.read_bvh(path)
    return b, b.names, np.array(b.parents), np.array(b.offsets) / 100, np.array(b.end_sites) / 100


def pairs(names, twins):
    return {(names[k], names[t]) for k, t in enumerate(twins) if k < t}


# ---- the role table -------------------------------------------------------------------

def test_role_table_is_consistent():
    by_name = rig.ROLE_BY_NAME
    assert len(by_name) == len(rig.ROLES) == 7 + 2 * 11
    for role in rig.ROLES:
        twin = by_name[role.twin]
        assert twin.twin == role.name and twin.part == role.part
        assert (role.side is None) == (role.twin == role.name)
        if role.side:
            assert role.name.startswith(role.side + "_") and twin.side != role.side
    for members in rig.JOINT_SETS.values():
        assert set(members) <= set(by_name) and len(set(members)) == len(members)


@pytest.mark.parametrize("asf", _asf_files(), ids=lambda p: p.name)
def test_cmu_roles_give_todays_joint_sets(asf):
    sk, names, parents, offsets, ends = cmu_arrays(asf)
    twins = rig.find_twins(names)
    np.testing.assert_array_equal(twins, sk.twin_index)
    roles = rig.find_roles(names, parents, offsets, twins)
    for name, members in CMU_JOINT_SETS.items():
        assert rig.role_joints(roles, name) == members
    assert roles["root"] == "root" and roles["left_wrist"] == "lwrist"
    assert roles["left_hand"] == "lhand" and roles["right_thumb"] == "rthumb"
    assert "lhipjoint" not in roles.values()


# ---- twins ------------------------------------------------------------------------------

@needs_bvh
def test_bandai_twins_are_the_eight_suffix_pairs():
    b, names, *_ = bvh_arrays(BANDAI[0])
    expected = {(f"{j}_L", f"{j}_R") for j in ("Shoulder", "UpperArm", "LowerArm", "Hand",
                                               "UpperLeg", "LowerLeg", "Foot", "Toes")}
    assert pairs(names, rig.find_twins(names)) == expected


@needs_bvh
@pytest.mark.parametrize("path", ICLONE, ids=lambda p: p.name)
def test_iclone_twins_are_the_42_cc_base_pairs(path):
    b, names, *_ = bvh_arrays(path)
    found = pairs(names, rig.find_twins(names))
    expected = {(n, n.replace("CC_Base_L_", "CC_Base_R_")) for n in names
                if n.startswith("CC_Base_L_")}
    assert len(expected) == 42
    assert {tuple(sorted(p)) for p in found} == {tuple(sorted(p)) for p in expected}


@pytest.mark.parametrize("left, right", [
    ("mixamorig:LeftUpLeg", "mixamorig:RightUpLeg"),   # Mixamo
    ("LeftToe", "RightToe"),                           # LAFAN1, Rokoko
    ("LeftUpperLeg", "RightUpperLeg"),                 # Xsens
    ("thigh.L", "thigh.R"),                            # Blender, Rigify
    ("thigh_l", "thigh_r"), ("upperarm_twist_01_l", "upperarm_twist_01_r"),  # Unreal
    ("CC_Base_L_Thigh", "CC_Base_R_Thigh"),            # iClone
    ("L_Hip", "R_Hip"), ("UpperLeg_L", "UpperLeg_R"),  # SMPL, Bandai
    ("lfemur", "rfemur"), ("LHipJoint", "RHipJoint"),  # CMU ASF, CMU BVH
    ("Bip01 L Thigh", "Bip01 R Thigh"),                # 3ds Max biped
    ("left_arm", "right_arm"), ("LEFT_ARM", "RIGHT_ARM"), ("HandLeft", "HandRight"),
    ("ArmL", "ArmR"),
])
def test_twins_from_each_naming_scheme(left, right):
    names = ["Hips", left, "Spine", right, "Head"]
    np.testing.assert_array_equal(rig.find_twins(names), [0, 3, 2, 1, 4])


def test_names_without_a_counterpart_stay_alone():
    names = ["root", "rhythm", "lowerback", "L5", "L3", "T12", "Spine", "Left", "RightHand",
             "lower", "rower_x", "LeftArm"]
    twins = rig.find_twins(names)
    assert pairs(names, twins) == set()


# ---- roles -------------------------------------------------------------------------------

def tree(edges):
    """(names, parents, offsets) from (child, parent) edges in parent-first order."""
    names = [c for c, _ in edges]
    parents = [names.index(p) if p else -1 for _, p in edges]
    return names, np.array(parents), np.ones((len(names), 3))


def sided(chain, parent, sides=("Left", "Right"), fmt="{side}{name}"):
    out = []
    for side in sides:
        prev = parent
        for name in chain:
            joint = fmt.format(side=side, name=name)
            out.append((joint, prev))
            prev = joint
    return out


MIXAMO = ([("Hips", None)] + sided(["UpLeg", "Leg", "Foot", "Toe"], "Hips")
          + [("Spine", "Hips"), ("Spine1", "Spine"), ("Spine2", "Spine1"), ("Neck", "Spine2"),
             ("Head", "Neck")] + sided(["Shoulder", "Arm", "ForeArm", "Hand"], "Spine2"))
XSENS = ([("Pelvis", None), ("L5", "Pelvis"), ("L3", "L5"), ("T12", "L3"), ("T8", "T12"),
          ("Neck", "T8"), ("Head", "Neck")]
         + sided(["Shoulder", "UpperArm", "ForeArm", "Hand"], "T8")
         + sided(["UpperLeg", "LowerLeg", "Foot", "Toe"], "Pelvis"))
ROKOKO = ([("Hips", None)] + sided(["Thigh", "Shin", "Foot", "Toe"], "Hips")
          + [("Spine1", "Hips"), ("Spine2", "Spine1"), ("Spine3", "Spine2"),
             ("Spine4", "Spine3"), ("Neck", "Spine4"), ("Head", "Neck")]
          + sided(["Shoulder", "Arm", "ForeArm", "Hand"], "Spine4"))
UNREAL = ([("root", None), ("pelvis", "root"), ("spine_01", "pelvis"), ("spine_02", "spine_01"),
           ("spine_03", "spine_02"), ("neck_01", "spine_03"), ("head", "neck_01")]
          + sided(["clavicle", "upperarm", "lowerarm", "hand"], "spine_03", ("l", "r"),
                  "{name}_{side}")
          + sided(["thumb_01", "thumb_02"], "hand_l", ("l",), "{name}_{side}")
          + sided(["thumb_01", "thumb_02"], "hand_r", ("r",), "{name}_{side}")
          + sided(["thigh", "calf", "foot", "ball"], "pelvis", ("l", "r"), "{name}_{side}"))
RIGIFY = ([("spine", None), ("spine.001", "spine"), ("spine.002", "spine.001"),
           ("spine.003", "spine.002"), ("spine.004", "spine.003"), ("spine.005", "spine.004"),
           ("spine.006", "spine.005")]
          + sided(["shoulder", "upper_arm", "forearm", "hand"], "spine.003", ("L", "R"),
                  "{name}.{side}")
          + sided(["thigh", "shin", "foot", "toe"], "spine", ("L", "R"), "{name}.{side}"))
SMPL = ([("pelvis", None), ("Spine1", "pelvis"), ("Spine2", "Spine1"), ("Spine3", "Spine2"),
         ("Neck", "Spine3"), ("Head", "Neck")]
        + sided(["Hip", "Knee", "Ankle", "Foot"], "pelvis", ("L", "R"), "{side}_{name}")
        + sided(["Collar", "Shoulder", "Elbow", "Wrist", "Hand"], "Spine3", ("L", "R"),
                "{side}_{name}"))


@pytest.mark.parametrize("edges, expected", [
    (MIXAMO, {"root": "Hips", "spine": "Spine", "spine_upper": "Spine1", "chest": "Spine2",
              "neck": "Neck", "head": "Head", "left_clavicle": "LeftShoulder",
              "left_shoulder": "LeftArm", "left_elbow": "LeftForeArm", "left_wrist": "LeftHand",
              "left_hip": "LeftUpLeg", "left_knee": "LeftLeg", "left_ankle": "LeftFoot",
              "left_toes": "LeftToe"}),
    (XSENS, {"root": "Pelvis", "spine": "L5", "spine_upper": "T12", "chest": "T8",
             "neck": "Neck", "head": "Head", "left_clavicle": "LeftShoulder",
             "left_shoulder": "LeftUpperArm", "left_elbow": "LeftForeArm",
             "left_hip": "LeftUpperLeg", "left_knee": "LeftLowerLeg", "left_toes": "LeftToe"}),
    (ROKOKO, {"root": "Hips", "spine": "Spine1", "spine_upper": "Spine3", "chest": "Spine4",
              "left_clavicle": "LeftShoulder", "left_shoulder": "LeftArm",
              "left_hip": "LeftThigh", "left_knee": "LeftShin", "left_ankle": "LeftFoot"}),
    (UNREAL, {"root": "pelvis", "spine": "spine_01", "spine_upper": "spine_02",
              "chest": "spine_03", "neck": "neck_01", "head": "head",
              "left_clavicle": "clavicle_l", "left_shoulder": "upperarm_l",
              "left_elbow": "lowerarm_l", "left_wrist": "hand_l", "left_thumb": "thumb_01_l",
              "left_hip": "thigh_l", "left_knee": "calf_l", "left_ankle": "foot_l",
              "left_toes": "ball_l", "right_toes": "ball_r"}),
    (RIGIFY, {"root": "spine", "spine": "spine.001", "spine_upper": "spine.002",
              "chest": "spine.003", "neck": "spine.004", "neck_upper": "spine.005",
              "head": "spine.006", "left_clavicle": "shoulder.L",
              "left_shoulder": "upper_arm.L", "left_elbow": "forearm.L", "left_wrist": "hand.L",
              "left_hip": "thigh.L", "left_knee": "shin.L", "left_ankle": "foot.L",
              "left_toes": "toe.L"}),
    (SMPL, {"root": "pelvis", "chest": "Spine3", "left_hip": "L_Hip", "left_knee": "L_Knee",
            "left_ankle": "L_Ankle", "left_toes": "L_Foot", "left_clavicle": "L_Collar",
            "left_shoulder": "L_Shoulder", "left_elbow": "L_Elbow", "left_wrist": "L_Wrist",
            "left_hand": "L_Hand"}),
], ids=["mixamo-lafan1", "xsens", "rokoko", "unreal", "rigify", "smpl"])
def test_roles_of_other_tools(edges, expected):
    names, parents, offsets = tree(edges)
    roles = rig.find_roles(names, parents, offsets, rig.find_twins(names))
    assert {r: roles.get(r) for r in expected} == expected
    # the paper's 15, every side present, and no joint in two roles
    assert all(r in roles for r in ("left_hip", "right_hip", "left_knee", "right_knee"))
    assert len(set(roles.values())) == len(roles)


def test_unreal_thumb_chain_gives_its_top_and_a_role_on_two_branches_is_an_error():
    names, parents, offsets = tree(UNREAL)
    assert "left_fingers" not in rig.find_roles(names, parents, offsets, rig.find_twins(names))
    names, parents, offsets = tree(MIXAMO + [("LeftUpperArm", "Spine2"), ("RightUpperArm", "Spine2")])
    with pytest.raises(SkeletonError, match="two joints, (LeftArm and LeftUpperArm|LeftUpperArm and LeftArm)"):
        rig.find_roles(names, parents, offsets, rig.find_twins(names))


README_ROLES = {
    "bandai": {"root": "Hips", "spine": "Spine", "chest": "Chest", "neck": "Neck",
               "head": "Head", "left_hip": "UpperLeg_L", "right_hip": "UpperLeg_R",
               "left_knee": "LowerLeg_L", "right_knee": "LowerLeg_R",
               "left_shoulder": "UpperArm_L", "right_shoulder": "UpperArm_R",
               "left_elbow": "LowerArm_L", "right_elbow": "LowerArm_R"},
    "iclone": {"root": "CC_Base_Hip", "spine": "CC_Base_Waist", "spine_upper": "CC_Base_Spine01",
               "chest": "CC_Base_Spine02", "neck": "CC_Base_NeckTwist01",
               "neck_upper": "CC_Base_NeckTwist02", "head": "CC_Base_Head",
               "left_hip": "CC_Base_L_Thigh", "right_hip": "CC_Base_R_Thigh",
               "left_knee": "CC_Base_L_Calf", "right_knee": "CC_Base_R_Calf",
               "left_shoulder": "CC_Base_L_Upperarm", "right_shoulder": "CC_Base_R_Upperarm",
               "left_elbow": "CC_Base_L_Forearm", "right_elbow": "CC_Base_R_Forearm"},
}


def _readme_reflections(names):
    """The README's M: Bandai by joint, iClone S_w on the body (the face: see the rig file)."""
    out = []
    for n in names:
        if n.endswith(("_L", "_R")):
            out.append(-np.eye(3))
        elif n in ("Spine", "Chest", "Neck", "Head"):
            out.append(np.diag([1.0, 1.0, -1.0]))
        elif n == "Hips":
            out.append(np.diag([1.0, -1.0, 1.0]))
        else:
            out.append(S_W)
    return np.array(out)


@needs_bvh
@pytest.mark.parametrize("path", [BANDAI[0]] + ICLONE if BANDAI else [], ids=lambda p: p.name)
def test_bvh_roles_from_names_and_builtin_table_equal_the_readme(path):
    b, names, parents, offsets, ends = bvh_arrays(path)
    truth = README_ROLES["bandai" if "bandai" in str(path) else "iclone"]
    from_names = rig.find_roles(names, parents, offsets, rig.find_twins(names))
    paper = tuple(truth[r] for r in rig.JOINT_SETS["paper"] if r in truth)
    assert rig.role_joints(from_names, "paper") == paper
    assert {r: from_names[r] for r in truth} == truth
    builtin = rig.resolve_rig(names, parents, offsets, ends)
    assert builtin.roles == from_names and set(builtin.role_source.values()) == {"rig file"}
    assert "upperback" not in builtin.roles and len(builtin.joint_set("paper")) == len(paper)


# ---- reflections ----------------------------------------------------------------------------

@pytest.mark.parametrize("asf", _asf_files(), ids=lambda p: p.name)
def test_cmu_reflections_from_rest_are_the_world_mirror(asf):
    sk, names, parents, offsets, ends = cmu_arrays(asf)
    twins = rig.find_twins(names)
    m, ambiguous = rig.reflections_from_rest(parents, offsets, ends, twins)
    np.testing.assert_array_equal(m, np.broadcast_to(S_W, m.shape))
    # the thigh is not along an axis: the rest pose rules out Bandai's −I there
    candidates, fits = rig.reflection_candidates(parents, offsets, ends, twins)
    assert fits.all()
    assert not any(np.array_equal(c, -np.eye(3)) for c in candidates[names.index("lfemur")])
    r = rig.resolve_rig(names, parents, offsets, ends)
    np.testing.assert_allclose(r.root_frame, np.eye(3), atol=1e-12)
    # the resolved rig's own asymmetry is the skeleton's (bmsdb.skeleton's bound)
    np.testing.assert_allclose(rig.chain_asymmetry(parents, r.asymmetry)[1:],
                               sk.chain_asymmetry()[sk.parents[1:]], atol=1e-12)


@needs_bvh
@pytest.mark.parametrize("path", BANDAI + ICLONE, ids=lambda p: p.name)
def test_builtin_reflections_equal_the_readme_and_fit_the_rest_pose(path):
    b, names, parents, offsets, ends = bvh_arrays(path)
    r = rig.resolve_rig(names, parents, offsets, ends)
    truth = _readme_reflections(names)
    face = _face(names, parents)
    body = ~face
    np.testing.assert_array_equal(r.reflections[body], truth[body])
    assert set(r.mirror_source) == {"rig file"}
    # every table entry is one the rest pose allows, and M_twin = M_jᵀ
    candidates, fits = rig.reflection_candidates(parents, offsets, ends, r.twins)
    assert fits.all()
    for k, cands in enumerate(candidates):
        assert any(np.array_equal(c, r.reflections[k]) for c in cands), names[k]
        np.testing.assert_array_equal(r.reflections[r.twins[k]], r.reflections[k].T)
    # the rest pose alone settles joints whose children spread off one axis
    m, ambiguous = rig.reflections_from_rest(parents, offsets, ends, r.twins)
    for joint in ("Hips", "CC_Base_Pelvis", "CC_Base_FacialBone"):
        if joint in names:
            k = names.index(joint)
            assert not ambiguous[k] and np.array_equal(m[k], r.reflections[k])
    if "CC_Base_Hip" in names:   # iClone's zero pose is its own mirror: S_w by preference
        np.testing.assert_array_equal(m[body], truth[body])
    # M_root = A·S_w·Aᵀ, A a rotation
    root = names.index(r.roles["root"])
    a = r.root_frame
    np.testing.assert_allclose(a @ a.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(a) == pytest.approx(1.0)
    np.testing.assert_allclose(a @ S_W @ a.T, r.reflections[root], atol=1e-12)


def _face(names, parents):
    if "CC_Base_FacialBone" not in names:
        return np.zeros(len(names), bool)
    fb = names.index("CC_Base_FacialBone")
    out = np.zeros(len(names), bool)
    for k in range(len(names)):
        j = k
        while j >= 0 and j != fb:
            j = parents[j]
        out[k] = j == fb
    return out


@needs_bvh
def test_bandai_root_frame_and_iclone_face_are_as_the_data_says():
    b, names, parents, offsets, ends = bvh_arrays(BANDAI[0])
    a = rig.resolve_rig(names, parents, offsets, ends).root_frame
    # Hips: the left hip at local −y, the spine along local +x
    np.testing.assert_array_equal(a, [[0, 1, 0], [-1, 0, 0], [0, 0, 1]])
    b, names, parents, offsets, ends = bvh_arrays(ICLONE[0])
    r = rig.resolve_rig(names, parents, offsets, ends)
    rot, trans, has_pos = nm.local_motion(b)
    rot_m, _ = nm.mirror_motion(b.parents, r.twins, r.reflections, rot[:3], trans[:3], has_pos)
    face = _face(names, parents)
    # the face's constant pose is its own mirror with the table's reflections
    np.testing.assert_allclose(rot_m[:, face], rot[:3, face], atol=1e-3)   # channels to 0.02°


@needs_bvh
@pytest.mark.parametrize("path", BANDAI + ICLONE, ids=lambda p: p.name)
def test_root_frame_stands_the_subject_upright(path):
    b, names, parents, offsets, ends = bvh_arrays(path)
    r = rig.resolve_rig(names, parents, offsets, ends)
    rot, trans, _ = nm.local_motion(b, step=8)
    glob, _ = nm.forward(b.parents, rot, trans)
    root = names.index(r.roles["root"])
    tilt = [np.degrees(np.arccos(np.clip((g @ r.root_frame)[1, 1], -1, 1))) for g in glob[:, root]]
    assert np.median(tilt) < 25.0     # canonical up is world up, give or take a bow


def test_reflections_from_motion_recover_a_known_mirror():
    """A symmetric pose turned to any heading: the motion estimate is exact."""
    rng = np.random.default_rng(7)
    m_true = np.array([np.diag([1.0, -1.0, 1.0]), -np.eye(3), -np.eye(3)])   # root, L, R
    twins = np.array([0, 2, 1])
    frames, headings = [], []
    for _ in range(20):
        h = rng.uniform(-np.pi, np.pi)
        y = nm._axis_matrix("Y", np.degrees(h))
        g_root = y @ nm._axis_matrix("Z", 90.0)          # Bandai's Hips, standing
        g_left = y @ nm._axis_matrix("X", rng.uniform(-40, 40)) @ nm._axis_matrix("Z", 30.0)
        # the right side is the left's mirror through the subject's sagittal plane
        s = y @ S_W @ y.T
        g_right = s @ g_left @ m_true[1].T
        frames.append([g_root, g_left, g_right])
        headings.append(h)
    m = rig.reflections_from_motion(np.array(frames), twins, np.array(headings))
    np.testing.assert_array_equal(m, m_true)


# ---- the mirror on every shared BVH file ------------------------------------------------------

@needs_bvh
@pytest.mark.parametrize("path", BANDAI + ICLONE, ids=lambda p: p.name)
def test_mirror_forward_kinematics_equals_mirrored_positions(path):
    b, names, parents, offsets, ends = bvh_arrays(path)
    r = rig.resolve_rig(names, parents, offsets, ends)
    # every file, up to ~150 frames of it
    rot, trans, has_pos = nm.local_motion(b, step=max(1, len(b.frames) // 150))
    _, pos = nm.forward(b.parents, rot, trans)
    rot_m, trans_m = nm.mirror_motion(b.parents, r.twins, r.reflections, rot, trans, has_pos)
    _, pos_m = nm.forward(b.parents, rot_m, trans_m)
    err = np.linalg.norm(pos_m - pos[:, r.twins] @ S_W, axis=-1)
    # bound: the rest pose's own asymmetry along each chain (cm, the file's unit)
    bound = nm.mirror_bound(b.parents, r.twins, r.reflections, b.offsets, has_pos)
    assert (err <= bound[None] + 1e-6).all()
    assert bound.max() < (0.5 if "bandai" in str(path) else 3.0)
    # mirror twice is the identity
    rot_mm, trans_mm = nm.mirror_motion(b.parents, r.twins, r.reflections, rot_m, trans_m, has_pos)
    np.testing.assert_allclose(rot_mm, rot, atol=1e-12)
    np.testing.assert_allclose(trans_mm, trans, atol=1e-9)


# README "Facts checked": (file, stride T in frames, band / T, Z* and Z at the band)
WALKS = [("bandai/dataset-1_walk_normal_001.bvh", 32.5, 0.500, 0.9982, 0.9807),
         ("bandai/dataset-1_walk_happy_001.bvh", 30.6, 0.500, 0.9957, 0.9639),
         ("bandai/dataset-1_walk_tired_002.bvh", 32.2, 0.493, 0.9940, 0.9870),
         ("bandai/dataset-1_walk-back_giant_001.bvh", 39.7, 0.499, 0.9971, 0.9842),
         ("iclone/002_01.bvh", 66.2, 0.501, 0.9965, 0.9769)]


@needs_bvh
@pytest.mark.parametrize("walk", WALKS, ids=lambda w: Path(w[0]).stem)
def test_walk_anti_phase_band_at_half_the_stride(walk):
    """Heading-free Z and Z* on the paper's joints by role: the root's global
    rotation in its canonical frame with the heading removed, the rest local."""
    name, t_readme, band_readme, zs_readme, z_readme = walk
    b, names, parents, offsets, ends = bvh_arrays(SHARED_BVH / name)
    r = rig.resolve_rig(names, parents, offsets, ends)
    rot, trans, has_pos = nm.local_motion(b)
    glob, pos = nm.forward(b.parents, rot, trans)
    rot_m, trans_m = nm.mirror_motion(b.parents, r.twins, r.reflections, rot, trans, has_pos)
    glob_m, _ = nm.forward(b.parents, rot_m, trans_m)
    joints = [names.index(n) for n in r.joint_set("paper")]
    root = names.index(r.roles["root"])
    q = nm.paper_states(joints, root, r.root_frame, glob, rot)
    q_star = nm.paper_states(joints, root, r.root_frame, glob_m, rot_m)
    z, zs = nm.spectra(q, q_star)
    # the stride: the period of the ankles' separation along the walking direction
    forward = np.array([(g @ r.root_frame)[:, 2] for g in glob[:, root]]) * [1, 0, 1]
    forward /= np.linalg.norm(forward, axis=1, keepdims=True)
    la, ra = names.index(r.roles["left_ankle"]), names.index(r.roles["right_ankle"])
    stride = nm.period(np.einsum("ij,ij->i", pos[:, la] - pos[:, ra], forward))
    profile = np.array([nm.lag_mean(zs, k) for k in range(int(stride) + 2)])
    peaks = [k for k in range(1, len(profile) - 1) if 0.25 * stride <= k <= 0.75 * stride
             and profile[k - 1] <= profile[k] > profile[k + 1]]
    lag = max(peaks, key=lambda k: profile[k])
    left, mid, right = profile[lag - 1:lag + 2]
    band = lag + 0.5 * (left - right) / (left - 2 * mid + right)
    assert stride == pytest.approx(t_readme, abs=1.0)
    assert band / stride == pytest.approx(band_readme, abs=0.01)
    assert nm.lag_mean(zs, lag) == pytest.approx(zs_readme, abs=3e-4)
    assert nm.lag_mean(z, lag) == pytest.approx(z_readme, abs=3e-4)
    assert nm.lag_mean(zs, lag) > nm.lag_mean(z, lag) + 0.005


# ---- rig files -------------------------------------------------------------------------------

RIG = """\
name = "twelve"
[roles]
left_hip = "Jnt12"
right_hip = "Jnt20"
[twins]
"Jnt12" = "Jnt20"
[mirror]
"Jnt12" = [[-1, 0, 0], [0, 1, 0], [0, 0, 1]]
"Jnt3" = "-z"
"Jnt4" = "y x z"
"Jnt5" = "-I"
"""


def test_rig_file_parses_and_writes_back():
    spec = rig.parse_rig(RIG, "r.toml")
    assert spec.name == "twelve" and spec.roles == {"left_hip": "Jnt12", "right_hip": "Jnt20"}
    assert spec.twins == {"Jnt12": "Jnt20"}
    np.testing.assert_array_equal(spec.mirror["Jnt3"], np.diag([1, 1, -1]))
    np.testing.assert_array_equal(spec.mirror["Jnt4"], [[0, 1, 0], [1, 0, 0], [0, 0, 1]])
    np.testing.assert_array_equal(spec.mirror["Jnt5"], -np.eye(3))
    text = rig.rig_text(spec)
    assert rig.parse_rig(text) == spec
    assert '"Jnt12" = "-x"' in text
    for builtin in rig.builtin_rigs():
        assert rig.parse_rig(rig.rig_text(builtin)) == builtin


@pytest.mark.parametrize("text, line, message", [
    ("name = \n", 1, "not a rig file"),
    ("[roles]\nleft_hip = \"A\"\nleft_elbo = \"B\"\n", 3, "unknown role 'left_elbo'"),
    ("[roles]\nleft_hip = \"A\"\nright_hip = \"A\"\n", 3, "two roles"),
    ("colour = 1\n", 1, "unknown key"),
    ("[mirror]\n\"A\" = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\n", 2, "determinant \\+1"),
    ("[mirror]\n\"A\" = [[-1, 0, 0], [0, 2, 0], [0, 0, 1]]\n", 2, "not orthogonal"),
    ("[mirror]\n\"A\" = [[-1, 0], [0, 1]]\n", 2, "three rows"),
    ("[mirror]\n\"A\" = \"-w\"\n", 2, "not a matrix"),
    ("[twins]\n\"A\" = \"B\"\n\"B\" = \"C\"\n", 2, "not symmetric"),
    ("[twins]\n\"A\" = \"B\"\n\"C\" = \"B\"\n", 2, "not symmetric"),
    ("[twins]\n\"A\" = \"B\"\n[mirror]\n\"A\" = \"-x\"\n\"B\" = \"-I\"\n", 4, "transpose"),
])
def test_rig_file_errors_name_file_and_line(text, line, message):
    with pytest.raises(ParseError, match=message) as info:
        rig.parse_rig(text, "bad.toml")
    assert info.value.file == "bad.toml" and info.value.line == line


@needs_bvh
def test_rig_file_names_what_names_do_not_say():
    """Bandai with its joints renamed Jnt0…: names say nothing, the rig file does."""
    b, names, parents, offsets, ends = bvh_arrays(BANDAI[0])
    table = rig.resolve_rig(names, parents, offsets, ends)
    renamed = [f"Jnt{k}" for k in range(len(names))]
    rename = dict(zip(names, renamed))
    builtin = table.spec
    spec = rig.RigSpec(name="renamed", roles={r: rename[j] for r, j in builtin.roles.items()},
                       twins={rename[names[k]]: rename[names[t]] for k, t in enumerate(table.twins)
                              if k < t},
                       mirror={rename[j]: m for j, m in builtin.mirror.items()})
    spec = rig.parse_rig(rig.rig_text(spec), "renamed.toml")
    r = rig.resolve_rig(renamed, parents, offsets, ends, spec)
    np.testing.assert_array_equal(r.twins, table.twins)
    np.testing.assert_array_equal(r.reflections, table.reflections)
    np.testing.assert_array_equal(r.root_frame, table.root_frame)
    assert r.roles == {role: rename[j] for role, j in table.roles.items()}
    assert set(r.twin_source) == {"rig file", "unpaired"}
    # without the file: no pairs, no limb roles, and a clear gap rather than a guess
    bare = rig.resolve_rig(renamed, parents, offsets, ends)
    assert pairs(renamed, bare.twins) == set() and "left_hip" not in bare.roles


@needs_bvh
def test_rig_file_errors_against_a_skeleton():
    b, names, parents, offsets, ends = bvh_arrays(BANDAI[0])
    spec = rig.parse_rig('[roles]\nhead = "Head"\nleft_hip = "Thigh_L"\n', "x.toml")
    with pytest.raises(ParameterError, match="Thigh_L") as info:
        rig.resolve_rig(names, parents, offsets, ends, spec)
    assert (info.value.file, info.value.line) == ("x.toml", 3)
    spec = rig.parse_rig('[mirror]\n"Spine" = "-I"\n', "y.toml")
    with pytest.raises(ParameterError, match="own twin") as info:
        rig.resolve_rig(names, parents, offsets, ends, spec)
    assert info.value.line == 2
    spec = rig.parse_rig('[twins]\n"UpperLeg_L" = "LowerLeg_R"\n', "z.toml")
    with pytest.raises(SkeletonError, match="not twins"):
        rig.resolve_rig(names, parents, offsets, ends, spec)


@needs_bvh
def test_builtin_rigs_are_recognised_by_their_joint_names():
    for path, expected in ((BANDAI[0], "Bandai-Namco"), (ICLONE[0], "iClone CC"),
                           (ICLONE[-1], "iClone CC")):
        b = nm.read_bvh(path)
        assert rig.match_builtin(b.names).name == expected
        assert rig.match_builtin([n for n in b.names if not n.endswith("Toes_R")
                                  and n != "CC_Base_R_ToeBase"]) is None
    sk = bmsdb.read_asf(_asf_files()[0])
    assert rig.match_builtin(sk.names) is None
