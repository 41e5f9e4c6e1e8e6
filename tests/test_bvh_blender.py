"""Blender's own BVH importer agrees with the slow forward kinematics of the document,
and with the joint positions bmsdb computes for the BVH files it writes.

Needs Blender as a Python module (bpy, ~370 MB, in no extra of pyproject.toml);
skips, saying so, without it. To run it:

    .venv/bin/pip install --no-deps bpy && .venv/bin/pip install zstandard requests
    .venv/bin/python -m pytest -q tests/test_bvh_blender.py

(``--no-deps``: bpy 5.0 pins numpy < 2 and would downgrade the project's numpy;
it imports BVH files fine with numpy 2.)
"""
from __future__ import annotations

import numpy as np
import pytest

from bmsdb.io.bvh import read_bvh
from test_io_bvh import FIXTURE, SHARED_BVH, _id, _plain_positions

bpy = pytest.importorskip("bpy", reason="Blender's bpy module is not installed "
                                        "(pip install --no-deps bpy; see this file's docstring)")


def blender_files() -> list:
    names = ("bandai/dataset-1_walk_normal_001.bvh", "iclone/006_02.bvh")
    return [FIXTURE] + [SHARED_BVH / n for n in names if (SHARED_BVH / n).is_file()]


def blender_heads(path, frames) -> tuple[list[str], np.ndarray]:
    """World head of every pose bone at the given 0-based BVH frames, by Blender."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    result = bpy.ops.import_anim.bvh(
        filepath=str(path), global_scale=1.0, frame_start=1, use_fps_scale=False,
        rotate_mode="QUATERNION",
        # Blender's own axes are Z up, Y forward: from those, no conversion at all
        axis_forward="Y", axis_up="Z")
    assert result == {"FINISHED"}
    armature = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    assert np.allclose(np.array(armature.matrix_world), np.eye(4))
    scene, out = bpy.context.scene, []
    for frame in frames:
        scene.frame_set(1 + frame)      # the importer keys BVH frame i at frame_start + i
        out.append([list(armature.matrix_world @ bone.head) for bone in armature.pose.bones])
    return [bone.name for bone in armature.pose.bones], np.array(out, dtype=np.float64)


@pytest.mark.parametrize("path", blender_files(), ids=_id)
def test_blender_importer_agrees_with_the_document_kinematics(path):
    """To 1e-5 m (positions are in cm). Blender keeps the armature and its keys in
    float32 and re-expresses every rotation in each bone's rest frame, so it is a
    little less exact than bvhio: measured at most 3.6e-6 m, on the iClone fingers."""
    doc = read_bvh(path)
    frames = sorted({0, 1, doc.frames // 3, doc.frames // 2, doc.frames - 1})
    names, theirs = blender_heads(path, frames)
    theirs = theirs[:, [names.index(joint.name) for joint in doc.joints]]
    ours = _plain_positions(doc, frames)
    assert np.abs(ours - theirs).max() <= 1e-3
    # the check can fail: one frame off is centimetres off
    assert np.abs(_plain_positions(doc, [f + 1 for f in frames[:-1]]) - theirs[:-1]).max() > 0.1


# ---- the files bmsdb writes --------------------------------------------------------------
def exported_files(tmp_path) -> list:
    """(name, written BVH path): an AMC clip exported as BVH, a mirrored Bandai walk
    (written as BVH from its own hierarchy) and a mirrored iClone walk."""
    import bmsdb
    from conftest import FIXTURES
    out = []
    amc = bmsdb.read_clip(FIXTURES / "07_01.amc")[:120]
    amc.write(tmp_path / "07_01.bvh", "bvh")
    out.append(tmp_path / "07_01.bvh")
    for source in (SHARED_BVH / "bandai" / "dataset-1_walk_normal_001.bvh", FIXTURE):
        if source.is_file():
            target = tmp_path / f"{source.stem}-mirror.bvh"
            bmsdb.read_clip(source).mirrored().write(target, "bvh")
            out.append(target)
    return out


def test_blender_imports_what_bmsdb_writes_with_bmsdb_s_joint_positions(tmp_path):
    """Blender's joint heads (cm, no axis conversion) equal ``clip.positions`` of the
    clip read back, to 1e-5 m (Blender keeps float32). Measured at most 2.6e-7 m
    (07_01 as BVH), 5.8e-7 m (Bandai walk mirrored), 3.8e-6 m (iClone 002_01
    mirrored, on its fingers)."""
    import bmsdb
    for path in exported_files(tmp_path):
        clip = bmsdb.read_clip(path)
        frames = sorted({0, 1, clip.frames // 2, clip.frames - 1})
        names, theirs = blender_heads(path, frames)
        theirs = theirs[:, [names.index(n) for n in clip.joint_names]] / 100.0
        ours = clip.positions[frames]
        error = np.abs(ours - theirs).max()
        assert error <= 1e-5, (path.name, error)
        # the check can fail: the clip before mirroring is elsewhere
        if "mirror" in path.name:
            assert np.abs(clip.mirrored().positions[frames] - theirs).max() > 0.05
