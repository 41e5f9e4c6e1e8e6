"""read_clip on real CMU data: DESIGN.md §2 reference values, frame rates, API."""
from __future__ import annotations

import numpy as np
import pytest

import bmsdb
from conftest import FIXTURES

REFERENCE_QUATERNIONS = {  # 07_01 frame 1, sign with w >= 0
    "root": (0.997468, 0.046716, 0.044336, 0.030163),
    "lfemur": (0.952241, 0.196954, 0.113188, -0.204044),
    "rhumerus": (0.730485, 0.220960, 0.012339, 0.646077),
}
REFERENCE_POSITIONS = {  # metres
    (0, "ltibia"): (0.5433, 0.0902, -2.1528),
    (0, "head"): (0.5056, 1.5117, -1.8365),
    (0, "lradius"): (0.6832, 1.0190, -1.4833),
    (99, "lradius"): (0.7555, 0.9398, -0.5759),
}


def test_reference_quaternions_07_01(walk):
    index = {n: k for k, n in enumerate(walk.joint_names)}
    for name, expected in REFERENCE_QUATERNIONS.items():
        np.testing.assert_allclose(walk.quaternions[0, index[name]], expected, atol=1e-4)


def test_reference_positions_07_01(walk):
    index = {n: k for k, n in enumerate(walk.joint_names)}
    for (frame, name), expected in REFERENCE_POSITIONS.items():
        np.testing.assert_allclose(walk.positions[frame, index[name]], expected, atol=1e-4)


def test_clip_api_shapes_and_metadata(walk):
    assert walk.name == "07_01" and walk.frames == 316 and walk.fps == 120.0
    assert walk.duration == pytest.approx(316 / 120)
    assert walk.quaternions.shape == (316, 31, 4)
    assert walk.positions.shape == (316, 31, 3)
    np.testing.assert_allclose(np.linalg.norm(walk.quaternions, axis=-1), 1.0, atol=1e-12)
    assert (walk.quaternions[..., 0] >= 0).all()
    q, names = walk.states()
    assert q.shape == (316, 15, 4) and names[0] == "root"
    assert walk.skeleton.height == pytest.approx(1.51, abs=0.05)


def test_asf_found_by_cmu_naming_and_fps_from_sheet(shared_cmu):
    clip = bmsdb.read_clip(shared_cmu / "60_01.amc", meta=shared_cmu / "cmu-mocap-index.tsv")
    assert clip.fps == 60.0 and clip.skeleton.name == "60"
    assert clip.metadata["description"] == "salsa dance"
    assert bmsdb.read_clip(shared_cmu / "07_01.amc", meta=shared_cmu / "cmu-mocap-index.tsv").fps == 120
    assert bmsdb.read_clip(shared_cmu / "60_01.amc", fps=30).fps == 30  # the caller wins
    assert bmsdb.read_clip(shared_cmu / "60_01.amc").fps == 120  # neither says: 120


def test_slices_and_reversal(walk):
    part = walk.slice(10, 50)
    assert part.frames == 40
    np.testing.assert_array_equal(part.quaternions, walk.quaternions[10:50])
    np.testing.assert_array_equal(walk[10:50].motion.values, part.motion.values)
    back = walk.reversed()
    np.testing.assert_array_equal(back.quaternions, walk.quaternions[::-1])
    np.testing.assert_array_equal(back.reversed().motion.values, walk.motion.values)
    with pytest.raises(bmsdb.ParameterError):
        walk.slice(50, 10)


def test_amc_write_and_read_back_is_identical(tmp_path, dance):
    out = tmp_path / "copy.amc"
    dance.write_amc(out)
    again = bmsdb.read_clip(out, asf=FIXTURES / "05.asf")
    np.testing.assert_array_equal(again.motion.values, dance.motion.values)
    np.testing.assert_array_equal(again.quaternions, dance.quaternions)
    mirrored = tmp_path / "mirror.amc"
    dance.mirrored().write_amc(mirrored)
    np.testing.assert_array_equal(bmsdb.read_clip(mirrored, asf=FIXTURES / "05.asf").motion.values,
                                  dance.mirrored().motion.values)


def test_every_shared_clip_matches_the_plain_reader(shared_cmu):
    from plain_reader import plain_read_amc
    for amc in sorted(shared_cmu.glob("*.amc")):
        clip = bmsdb.read_clip(amc)
        frames = plain_read_amc(amc)
        assert clip.frames == len(frames), amc.name
        cols = clip.motion.columns()
        for f in (0, len(frames) // 2, len(frames) - 1):
            for bone, values in frames[f].items():
                np.testing.assert_array_equal(clip.motion.values[f, cols[bone]], values)
