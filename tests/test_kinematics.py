"""Forward kinematics and the mirror image, against physical facts on real clips."""
from __future__ import annotations

import numpy as np
import pytest

import bmsdb
from bmsdb.io.amc import Motion
from bmsdb.kinematics import (forward_kinematics, local_quaternions, mirror_permutation,
                              mirror_positions, mirror_states, states)
from bmsdb.rotations import (axis_quaternion, canonical_sign, quaternion_multiply,
                             quaternion_to_matrix)
from conftest import FIXTURES, shared_amc_files
from plain_reader import plain_local_matrix, plain_positions, plain_read_amc, plain_read_asf

SHARED = shared_amc_files()


def _index(clip):
    return {n: k for k, n in enumerate(clip.joint_names)}


def test_quaternions_match_plain_matrices(walk):
    bones, parent, unit = plain_read_asf(FIXTURES / "07.asf")
    frames = plain_read_amc(FIXTURES / "07_01.amc")
    index = _index(walk)
    for f in (0, 150, 315):
        for name, values in frames[f].items():
            if name == "root":
                continue
            m = np.array(plain_local_matrix(bones[name], values))
            np.testing.assert_allclose(quaternion_to_matrix(walk.quaternions[f, index[name]]), m,
                                       atol=1e-12)


def test_positions_match_plain_forward_kinematics(walk):
    bones, parent, unit = plain_read_asf(FIXTURES / "07.asf")
    frames = plain_read_amc(FIXTURES / "07_01.amc")
    index = _index(walk)
    for f in (0, 99, 315):
        expected = plain_positions(bones, parent, unit, frames[f])
        for name, p in expected.items():
            np.testing.assert_allclose(walk.positions[f, index[name]], p, atol=1e-12)


@pytest.mark.skipif(not SHARED, reason="shared CMU folder is absent")
@pytest.mark.parametrize("amc", SHARED, ids=lambda p: p.stem)
def test_every_shared_clip_fk_and_mirror(amc):
    clip = bmsdb.read_clip(amc)
    sk = clip.skeleton
    pos = clip.positions
    assert np.isfinite(pos).all()
    # bone lengths stay under forward kinematics
    seg = np.linalg.norm(pos[:, 1:] - pos[:, sk.parents[1:]], axis=-1)
    np.testing.assert_allclose(seg, np.broadcast_to(np.linalg.norm(sk.offsets[1:], axis=1), seg.shape),
                               atol=1e-9)
    # the channel mirror is the rotation mirror (CMU axes satisfy C_r = S·C_l·S)
    assert sk.channel_mirror_exact()
    mirrored = clip.mirrored()
    names = sk.names
    perm = mirror_permutation(sk, names)
    q_star = mirror_states(clip.quaternions, perm)
    dots = np.abs(np.sum(canonical_sign(q_star) * mirrored.quaternions, axis=-1))
    np.testing.assert_allclose(dots, 1.0, atol=1e-12)
    # on the raw skeleton: within its own asymmetry, bone by bone
    err = np.linalg.norm(mirrored.positions - mirror_positions(sk, pos), axis=-1)
    bound = sk.chain_asymmetry()
    assert (err <= bound[None] + 1e-9).all()
    # on the symmetrized skeleton: exact
    sym = sk.symmetrized()
    assert sym.channel_mirror_exact()
    sym_pos = forward_kinematics(sym, local_quaternions(sym, clip.motion.values, clip.motion.layout),
                                 clip.translation)
    values_m = bmsdb.kinematics.mirror_values(sym, clip.motion.values, clip.motion.layout)
    sym_mirror = forward_kinematics(sym, local_quaternions(sym, values_m, clip.motion.layout),
                                    bmsdb.kinematics.root_translation(sym, values_m, clip.motion.layout))
    np.testing.assert_allclose(sym_mirror, mirror_positions(sym, sym_pos), atol=1e-9)
    # mirror twice is the identity
    np.testing.assert_array_equal(mirrored.mirrored().motion.values, clip.motion.values)


def test_raw_skeleton_asymmetry_is_a_few_centimetres(walk):
    bound = walk.skeleton.chain_asymmetry()
    assert 0.001 < bound.max() < 0.10  # CMU skeletons: left and right differ by cm


def _rest_motion(skeleton, **channels):
    from bmsdb.io.amc import channel_layout
    layout = channel_layout(skeleton)
    values = np.zeros((1, sum(len(d) for _, d in layout)))
    col = 0
    for name, dofs in layout:
        for k, d in enumerate(dofs):
            values[0, col + k] = channels.get(f"{name}_{d}", 0.0)
        col += len(dofs)
    return Motion(values=values, layout=layout)


def _positions(skeleton, **channels):
    motion = _rest_motion(skeleton, **channels)
    clip = bmsdb.Clip("t", skeleton, motion)
    return clip.positions[0], _index(clip)


def test_knee_flexion_swings_the_ankle_back_and_keeps_the_knee(walk):
    rest, index = _positions(walk.skeleton)
    bent, _ = _positions(walk.skeleton, ltibia_rx=90.0)
    knee, ankle = index["lfemur"], index["ltibia"]
    np.testing.assert_allclose(bent[knee], rest[knee], atol=1e-12)
    assert bent[ankle][2] < rest[ankle][2] - 0.3  # backwards is −Z
    assert bent[ankle][1] > rest[ankle][1] + 0.3  # and up towards the knee


def test_hip_flexion_moves_the_knee_forward(walk):
    rest, index = _positions(walk.skeleton)
    flexed, _ = _positions(walk.skeleton, lfemur_rx=-60.0)
    knee = index["lfemur"]
    assert flexed[knee][2] > rest[knee][2] + 0.2  # forwards is +Z


def test_mirror_states_twice_is_identity_and_swaps_twins(walk):
    q, names = walk.states("all", root="full")
    perm = mirror_permutation(walk.skeleton, names)
    np.testing.assert_array_equal(mirror_states(mirror_states(q, perm), perm), q)
    assert names[perm[names.index("lfemur")]] == "rfemur"
    with pytest.raises(bmsdb.ParameterError):
        mirror_permutation(walk.skeleton, ("lfemur",))


def test_heading_free_states_ignore_where_the_subject_faces(walk):
    turn = axis_quaternion("y", np.full(walk.frames, 1.1))
    local = walk.quaternions.copy()
    local[:, 0] = canonical_sign(quaternion_multiply(turn, local[:, 0]))
    free, _ = states(walk.skeleton, walk.quaternions, "paper", "heading-free")
    free_turned, _ = states(walk.skeleton, local, "paper", "heading-free")
    np.testing.assert_allclose(free_turned, free, atol=1e-12)
    full, _ = states(walk.skeleton, local, "paper", "full")
    assert np.abs(full[:, 0] - free[:, 0]).max() > 0.1
    none, names = states(walk.skeleton, local, "paper", "none")
    assert "root" not in names and none.shape[1] == 14


def test_joint_sets(walk):
    sk = walk.skeleton
    assert len(sk.joint_set("paper")) == 15
    assert set(sk.joint_set("legs")) >= {"lfemur", "rtibia"}
    assert "root" in sk.joint_set("all") and "lhipjoint" not in sk.joint_set("all")
    for bad in ("hands", ["nose"], []):
        with pytest.raises(bmsdb.ParameterError):
            sk.joint_set(bad)
    with pytest.raises(bmsdb.ParameterError):
        walk.states(root="sideways")


def test_any_dof_order_follows_the_general_path():
    """A bone listing ``dof rz rx ry`` applies rz first, then rx, then ry."""
    from bmsdb.io.asf import parse_asf
    text = (FIXTURES / "07.asf").read_text().replace("dof rx ry rz", "dof rz rx ry", 1)
    sk = parse_asf(text, name="07")
    assert sk.source.bone("lfemur").dof == ("rz", "rx", "ry")
    from bmsdb.io.amc import channel_layout
    layout = channel_layout(sk)
    rng = np.random.default_rng(4)
    values = rng.uniform(-170, 170, (7, sum(len(d) for _, d in layout)))
    q = local_quaternions(sk, values, layout)
    col = dict((n, c) for n, c in zip([n for n, _ in layout],
                                       np.cumsum([0] + [len(d) for _, d in layout])))
    bone = {"axis": list(sk.source.bone("lfemur").axis), "dof": ["rz", "rx", "ry"]}
    for f in range(7):
        v = values[f, col["lfemur"]:col["lfemur"] + 3]
        np.testing.assert_allclose(quaternion_to_matrix(q[f, sk.index["lfemur"]]),
                                   plain_local_matrix(bone, v.tolist()), atol=1e-12)


def test_cmu_joint_sets_by_role_are_the_bone_sets_of_before(walk):
    """Joint sets are defined by role now; on a CMU skeleton they are exactly the
    bone-name sets bmsdb had before."""
    from conftest import CMU_JOINT_SETS as before
    for name, bones in before.items():
        assert walk.skeleton.joint_set(name) == bones
