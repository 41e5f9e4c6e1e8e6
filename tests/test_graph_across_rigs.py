"""A motion graph over clips of two rigs: the same CMU trial as Acclaim AMC
(120 fps) and as iClone BVH (60 fps). The second is retargeted onto the first's
rig (bmsdb/retarget.py), transitions between them are found on the common
footing, and a walk through both is written on the first's rig, in its
format; a graph of version 1 (before retargeting) still reads."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest

import bmsdb
from bmsdb.graphs import build_graph_file, graph_walk, load_graph_clips
from bmsdb.motion_graph import load_graph
from bmsdb.rotations import quaternion_angle, quaternion_conjugate, quaternion_multiply
from conftest import FIXTURES, SHARED_CMU

ICLONE = FIXTURES.parent / "bvh" / "002_01.bvh"
AMC = SHARED_CMU / "02_01.amc"
V1_GRAPH = FIXTURES.parent / "graphs" / "walk-v1.json"
pytestmark = pytest.mark.skipif(not AMC.is_file(), reason="the shared CMU clip 02_01 is absent")


@pytest.fixture(scope="module")
def across(tmp_path_factory):
    folder = tmp_path_factory.mktemp("across")
    shutil.copy(AMC, folder / "02_01.amc")
    shutil.copy(SHARED_CMU / "02.asf", folder / "02.asf")
    graph = build_graph_file([folder / "02_01.amc", ICLONE], folder / "g.json")
    return folder, graph


def test_the_bvh_clip_is_retargeted_onto_the_amc_rig_and_both_have_nodes(across):
    folder, graph = across
    amc_record, bvh_record = graph.clips
    assert amc_record.retargeted_from is None
    assert bvh_record.retargeted_from == {"fps": 60.0, "frames": 171}
    assert bvh_record.fps == 120.0 and bvh_record.frames == 341
    nodes = {k: sum(n.clip == k for n in graph.nodes) for k in (0, 1)}
    assert nodes[0] > 10 and nodes[1] > 10, nodes
    between = [e for e in graph.edges if e.kind == "transition"
               and graph.nodes[e.source].clip != graph.nodes[e.target].clip]
    assert len(between) >= 10
    # the file says so, and reads back to the same records
    doc = json.loads((folder / "g.json").read_text())
    assert doc["version"] == 2 and doc["clips"][1]["retargeted_from"]["frames"] == 171
    assert load_graph(folder / "g.json").clips == graph.clips


def test_a_walk_through_both_is_written_on_the_first_rig_and_keeps_its_bones(across):
    folder, graph = across
    out = folder / "walk.amc"
    result = graph_walk(folder / "g.json", 20.0, out, seed=4)
    assert result["format"] == "amc" and result["asf"] is not None
    assert {s["clip"] for s in result["segments"]} == {"02_01", "002_01"}
    back = bmsdb.read_clip(out)
    assert back.skeleton.rig == bmsdb.read_clip(folder / "02_01.amc").skeleton.rig
    assert back.frames == 2400 and back.fps == 120
    # bone lengths are the rig's, whichever clip a frame came from
    sk, pos = back.skeleton, back.positions
    for k in range(1, len(sk.names)):
        np.testing.assert_allclose(np.linalg.norm(pos[:, k] - pos[:, sk.parents[k]], axis=1),
                                   np.linalg.norm(sk.offsets[k]), atol=1e-6)
    # no frame jumps more than the sources themselves move in a frame, with the
    # seams' blend spreading what differs between the rigs' postures
    clips = load_graph_clips(graph)
    own = np.concatenate([body_steps(c) for c in clips])
    assert body_steps(back).max() < 3 * np.percentile(own, 99.9)


def test_the_other_way_round_the_walk_is_bvh_on_the_iclone_rig(across):
    folder, _ = across
    build_graph_file([ICLONE, folder / "02_01.amc"], folder / "g2.json")
    result = graph_walk(folder / "g2.json", 10.0, folder / "walk2", seed=2)
    assert result["format"] == "bvh" and result["asf"] is None
    back = bmsdb.read_clip(folder / "walk2")   # no suffix: known by its first bytes
    assert back.skeleton.rig == "iClone CC" and back.fps == 60 and back.frames == 600
    assert {s["clip"] for s in result["segments"]} == {"02_01", "002_01"}


def test_a_walk_onto_a_bvh_rig_cannot_be_written_as_amc(across, tmp_path):
    folder, _ = across
    build_graph_file([ICLONE], tmp_path / "g.json")
    done = subprocess.run([sys.executable, "-m", "bmsdb_cli", "graph", "walk",
                           str(tmp_path / "g.json"), "--seconds", "2", "-o",
                           str(tmp_path / "w.amc")], capture_output=True, text=True)
    assert done.returncode == 2 and "AMC needs an Acclaim skeleton" in done.stderr
    assert not (tmp_path / "w.amc").exists()


def test_a_version_1_graph_still_reads(tmp_path):
    graph = load_graph(V1_GRAPH)
    assert all(r.retargeted_from is None for r in graph.clips)
    assert graph.summary()["nodes"] == len(graph.nodes) > 0


def body_steps(clip) -> np.ndarray:
    """Per frame: mean rotation change of the rotating bones (degrees)."""
    q = clip.quaternions[:, [clip.skeleton.index[n] for n in clip.skeleton.rotating]]
    change = quaternion_multiply(quaternion_conjugate(q[:-1]), q[1:])
    return np.degrees(quaternion_angle(change)).mean(axis=1)
