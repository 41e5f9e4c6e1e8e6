"""Motion graphs on real CMU walks: structure and pruning, the graph file, rotations
back to AMC channels, synthesized walks that read back and have no visible seams,
bad input, and ``bmsdb graph build|show|walk``."""
from __future__ import annotations

import itertools
import json
import subprocess
import sys

import numpy as np
import pytest

import bmsdb
from bmsdb.errors import FormatVersionError, ParameterError, ParseError
from bmsdb.motion_graph import (FORMAT, VERSION, MotionGraph, Segment, amc_values,
                                bone_angles, build_motion_graph, euler_from_matrix,
                                graph_of_pieces, largest_component, load_graph, random_walk,
                                save_graph, slerp, strongly_connected_components, synthesize,
                                walk)
from bmsdb.rotations import (euler_to_matrix, euler_to_quaternion, heading_angle,
                             quaternion_angle, quaternion_conjugate, quaternion_multiply)
from conftest import FIXTURES


def run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "bmsdb_cli", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd)


@pytest.fixture(scope="module")
def walks(shared_cmu_module):
    return [bmsdb.read_clip(shared_cmu_module / f"{n}.amc") for n in ("07_01", "07_02")]


@pytest.fixture(scope="module")
def shared_cmu_module():
    from conftest import SHARED_CMU
    if not SHARED_CMU.is_dir():
        pytest.skip(f"shared CMU folder {SHARED_CMU} is absent")
    return SHARED_CMU


@pytest.fixture(scope="module")
def walk_graph(walks):
    return build_motion_graph(walks)


# ---- strongly connected components ---------------------------------------------------

def reachable(n, successors, start):
    seen, todo = {start}, [start]
    while todo:
        for u in successors[todo.pop()]:
            if u not in seen:
                seen.add(u)
                todo.append(u)
    return seen


def test_tarjan_matches_mutual_reachability_on_random_graphs():
    rng = np.random.default_rng(5)
    for trial in range(30):
        n = int(rng.integers(1, 25))
        successors = [sorted(set(rng.integers(0, n, int(rng.integers(0, 3))).tolist()))
                      for _ in range(n)]
        reach = [reachable(n, successors, v) for v in range(n)]
        expected = {frozenset(u for u in range(n) if u in reach[v] and v in reach[u])
                    for v in range(n)}
        found = strongly_connected_components(n, successors)
        assert {frozenset(c) for c in found} == expected
        assert sorted(itertools.chain(*found)) == list(range(n))


def test_tarjan_is_iterative_on_a_long_cycle():
    n = 200_000  # far beyond Python's recursion limit
    components = strongly_connected_components(n, [[(k + 1) % n] for k in range(n)])
    assert len(components) == 1 and len(components[0]) == n


def test_pieces_and_pruning():
    # one clip of 100 frames: 60 -> 20 makes a loop [20, 60); 90 -> 10 another
    nodes, edges = graph_of_pieces([100], (False,), [((0, False), 60, (0, False), 20, 3.0),
                                                     ((0, False), 90, (0, False), 10, 4.0)])
    assert [(n.start, n.end) for n in nodes] == [(0, 10), (10, 20), (20, 60), (60, 90), (90, 100)]
    kept, kept_edges = largest_component(nodes, edges)
    assert [(n.start, n.end) for n in kept] == [(10, 20), (20, 60), (60, 90)]
    assert {(kept[e.source].start, kept[e.target].start, e.kind) for e in kept_edges} == {
        (10, 20, "continue"), (20, 60, "continue"), (60, 10, "transition"),
        (20, 20, "transition")}
    # no loop at all: nothing survives
    nodes, edges = graph_of_pieces([50], (False,), [((0, False), 10, (0, False), 30, 1.0)])
    assert largest_component(nodes, edges) == ([], [])


# ---- building on real walks --------------------------------------------------------------

def test_graph_of_two_walks_is_strongly_connected_with_mirror_pairs(walks, walk_graph):
    g = walk_graph
    summary = g.summary()
    assert summary["clips"] == 2 and summary["mirrored_edges"] > 0
    assert summary["unpruned"]["nodes"] >= summary["nodes"] > 50
    successors = [[e.target for e in out] for out in g.successors()]
    assert reachable(len(g.nodes), successors, 0) == set(range(len(g.nodes)))
    predecessors = [[] for _ in g.nodes]
    for e in g.edges:
        predecessors[e.target].append(e.source)
    assert reachable(len(g.nodes), predecessors, 0) == set(range(len(g.nodes)))
    by_piece = {(n.clip, n.mirrored, n.start, n.end): n for n in g.nodes}
    for e in g.edges:
        a, b = g.nodes[e.source], g.nodes[e.target]
        if e.kind == "continue":
            assert (a.clip, a.mirrored, a.end) == (b.clip, b.mirrored, b.start)
            continue
        half = g.half_window
        assert half <= a.end < walks[a.clip].frames - half and half <= b.start
        assert 0 <= e.distance_deg <= g.parameters["threshold_deg"]
    # every transition's mirror image (both sides mirrored) is there too, same distance
    transitions = {(g.nodes[e.source].clip, g.nodes[e.source].mirrored, g.nodes[e.source].end,
                    g.nodes[e.target].clip, g.nodes[e.target].mirrored, g.nodes[e.target].start):
                   e.distance_deg for e in g.edges if e.kind == "transition"}
    twins = 0
    for (ca, ma, i, cb, mb, j), d in transitions.items():
        mirror = (ca, not ma, i, cb, not mb, j)
        if mirror in transitions:
            twins += 1
            assert transitions[mirror] == pytest.approx(d)
    assert twins >= 0.8 * len(transitions)  # pruning may drop a few of one side
    assert by_piece  # nodes are unique pieces
    assert len(by_piece) == len(g.nodes)


def test_graph_file_round_trip_records_the_clips(tmp_path, walk_graph, walks):
    path = tmp_path / "walks.graph.json"
    save_graph(walk_graph, path)
    doc = json.loads(path.read_text())
    assert doc["format"] == FORMAT and doc["version"] == VERSION
    assert [c["name"] for c in doc["clips"]] == ["07_01", "07_02"]
    assert all(c["path"].endswith(".amc") and c["asf"].endswith("07.asf") and c["fps"] == 120
               for c in doc["clips"])
    back = load_graph(path)
    assert back.to_dict() == walk_graph.to_dict()


@pytest.mark.parametrize("text, error, message", [
    ("this is not json", ParseError, "not JSON"),
    ('{"nodes": []}', ParseError, "not a bmsdb motion graph"),
    (json.dumps({"format": FORMAT, "version": 99}), FormatVersionError, "version 99"),
    (json.dumps({"format": FORMAT, "version": VERSION, "parameters": {"fps": 120,
                                                                       "half_window": 2},
                 "clips": [], "nodes": [{"id": 0, "clip": 0, "mirrored": False, "start": 0,
                                         "end": 5}], "edges": []}), ParseError, "node 0"),
    (json.dumps({"format": FORMAT, "version": VERSION, "parameters": {"fps": 120,
                                                                       "half_window": 2},
                 "clips": [{"name": "x", "fps": 120, "frames": 9,
                            "retargeted_from": {"fps": "fast"}}], "nodes": [], "edges": []}),
     ParseError, "malformed motion graph"),
])
def test_a_file_that_is_no_graph_is_refused(tmp_path, text, error, message):
    path = tmp_path / "bad.json"
    path.write_text(text)
    with pytest.raises(error, match=message):
        load_graph(path)


def test_a_threshold_that_finds_nothing_is_a_clear_error(walk, run_clip):
    with pytest.raises(ParameterError, match="no transitions under 1°"):
        build_motion_graph([walk, run_clip], threshold_deg=1.0)


# ---- rotations back to channels ------------------------------------------------------------

def test_euler_extraction_inverts_every_order_and_both_solutions_are_the_rotation():
    rng = np.random.default_rng(2)
    angles = rng.uniform(-np.pi, np.pi, (500, 3))
    angles[:, 1] = rng.uniform(-1.55, 1.55, 500)
    for order in map("".join, itertools.permutations("xyz")):
        m = euler_to_matrix(angles, order)
        principal, alternate = euler_from_matrix(m, order)
        np.testing.assert_allclose(principal, angles, atol=1e-9)
        np.testing.assert_allclose(euler_to_matrix(alternate, order), m, atol=1e-12)
        locked = angles[:20].copy()
        locked[:, 1] = np.where(np.arange(20) % 2, np.pi / 2, -np.pi / 2)  # gimbal lock
        m = euler_to_matrix(locked, order)
        np.testing.assert_allclose(euler_to_matrix(euler_from_matrix(m, order)[0], order), m,
                                   atol=1e-12)


def test_bone_angles_for_one_two_and_three_dofs():
    rng = np.random.default_rng(4)
    for axes in ("x", "y", "z", "xz", "yz", "xy", "xyz", "zyx"):
        a = rng.uniform(-80, 80, (200, len(axes)))
        q = euler_to_quaternion(np.radians(a), axes)
        np.testing.assert_allclose(bone_angles(q, axes), a, atol=1e-9)
        # whole turns follow a reference
        np.testing.assert_allclose(bone_angles(q, axes, reference=a + 360.0), a + 360.0,
                                   atol=1e-9)


def test_channels_from_rotations_reproduce_the_clips(walk, dance):
    for clip in (walk, dance, walk.mirrored()):
        values = amc_values(clip.skeleton, clip.motion.layout, clip.quaternions,
                            clip.translation, clip.motion.values)
        np.testing.assert_allclose(values, clip.motion.values, atol=1e-9)


def test_slerp_ends_and_midpoint():
    q0 = euler_to_quaternion(np.radians([[10.0, 0, 0]]), "xyz")
    q1 = -euler_to_quaternion(np.radians([[50.0, 0, 0]]), "xyz")  # the other sign
    mid = slerp(np.stack([q0, q0, q0]), np.stack([q1, q1, q1]), np.array([0.0, 0.5, 1.0]))
    angles = np.degrees(2 * np.arctan2(np.abs(mid[:, 0, 1]), np.abs(mid[:, 0, 0])))
    np.testing.assert_allclose(angles, [10.0, 30.0, 50.0], atol=1e-9)


# ---- walks ------------------------------------------------------------------------------------

def body_steps(clip):
    """Per frame: mean rotation change of the rotating bones (degrees), root step (m)."""
    q = clip.quaternions[:, [clip.skeleton.index[n] for n in clip.skeleton.rotating]]
    change = quaternion_multiply(quaternion_conjugate(q[:-1]), q[1:])
    return (np.degrees(quaternion_angle(change)).mean(axis=1),
            np.linalg.norm(np.diff(clip.translation, axis=0), axis=1))


def test_random_walk_has_the_length_asked_and_follows_edges(walk_graph):
    segments = random_walk(walk_graph, 3600, np.random.default_rng(1))
    assert sum(s.frames for s in segments) == 3600
    pieces = {(n.clip, n.mirrored, n.start) for n in walk_graph.nodes}
    ends = {(n.clip, n.mirrored, n.end) for n in walk_graph.nodes}
    for before, after in zip(segments[:-1], segments[1:]):
        assert (before.clip, before.mirrored, before.end) in ends
        assert (after.clip, after.mirrored, after.start) in pieces
    long_enough = [s.frames >= 2 * walk_graph.half_window + 1 for s in segments[1:-1]]
    assert np.mean(long_enough) > 0.9  # only where no other way on
    assert any(s.mirrored for s in segments)
    assert random_walk(walk_graph, 3600, np.random.default_rng(1)) == segments


def test_a_synthesized_walk_reads_back_without_seams(tmp_path, walks, walk_graph):
    clip, segments = walk(walk_graph, walks, 30.0, seed=11)
    assert clip.frames == 3600 and clip.fps == 120
    assert len(segments) > 20 and any(s.mirrored for s in segments)
    path = tmp_path / "walk.amc"
    clip.write_amc(path)
    back = bmsdb.read_clip(path, asf=FIXTURES / "07.asf")
    np.testing.assert_array_equal(back.motion.values, clip.motion.values)

    # the sources' own frame-to-frame change, as played: the clips and their mirrors
    own = {k: body_steps(c) for k, c in enumerate(walks)}
    p99_body = np.percentile(np.concatenate([own[k][0] for k in own]), 99)
    p99_root = np.percentile(np.concatenate([own[k][1] for k in own]), 99)
    body, root = body_steps(back)
    w = walk_graph.half_window
    starts = np.cumsum([0] + [s.frames for s in segments])
    total = len(body)
    # where the source frames being blended move faster than that themselves
    # (07_01 has capture jitter at frames 30-38), their own change is the bound
    bound_body, bound_root = np.full(total, p99_body), np.full(total, p99_root)
    for s, seg in enumerate(segments):
        lo = 0 if s == 0 else max(0, starts[s] - w - 1)
        hi = min(total, starts[s + 1] + w + 1)
        frames = seg.start + np.arange(lo, hi) - starts[s]
        inside = (frames >= 0) & (frames < len(own[seg.clip][0]))
        bound_body[lo:hi][inside] = np.maximum(bound_body[lo:hi][inside],
                                               own[seg.clip][0][frames[inside]])
        bound_root[lo:hi][inside] = np.maximum(bound_root[lo:hi][inside],
                                               own[seg.clip][1][frames[inside]])
    seams = np.zeros(total, bool)
    for p in starts[1:-1]:
        seams[max(0, p - w - 1):p + w + 1] = True
    assert seams.sum() > 500
    # 2 %: the smoothstep blend adds at most 1.5/(2w + 2) of the pose difference per frame
    assert np.all(body[seams] <= 1.02 * bound_body[seams])
    assert np.all(root[seams] <= 1.01 * bound_root[seams])
    assert body[seams].max() < 1.25 * p99_body and root[seams].max() < 1.25 * p99_root
    # heading and position continue: the walker travels, never teleports
    heading = np.unwrap(heading_angle(back.quaternions[:, 0]))
    assert np.abs(np.diff(heading)).max() < np.radians(2.0)
    assert np.linalg.norm(back.translation[-1, [0, 2]] - back.translation[0, [0, 2]]) > 1.0


def test_same_seed_same_walk(walks, walk_graph):
    a, seg_a = walk(walk_graph, walks, 3.0, seed=5)
    b, seg_b = walk(walk_graph, walks, 3.0, seed=5)
    assert seg_a == seg_b
    np.testing.assert_array_equal(a.motion.values, b.motion.values)


def test_a_walk_within_one_segment_is_the_source_clip(walks, walk_graph):
    node = next(n for n in walk_graph.nodes if n.frames > 20 and not n.mirrored)
    segment = Segment(node.clip, False, node.start, node.end)
    out = synthesize(walk_graph, walks, [segment])
    source = walks[node.clip].slice(node.start, node.end)
    cols = out.motion.columns()
    for name, _ in out.motion.layout:
        if name != "root":  # the root's Euler angles follow continuity, checked below
            np.testing.assert_allclose(out.motion.values[:, cols[name]],
                                       source.motion.values[:, cols[name]], atol=1e-9)
    dots = np.abs(np.sum(out.quaternions * source.quaternions, axis=-1))
    assert dots.min() > 1 - 1e-12
    np.testing.assert_allclose(out.translation, source.translation, atol=1e-12)


def test_a_walk_into_the_mirror_turns_left_and_right():
    g = MotionGraph([], [], [], {"fps": 120, "half_window": 2})
    clip = bmsdb.read_clip(FIXTURES / "07_01.amc")
    mirrored = synthesize(g, [clip], [Segment(0, True, 10, 60)])
    expected = clip.mirrored().slice(10, 60)
    dots = np.abs(np.sum(mirrored.quaternions * expected.quaternions, axis=-1))
    assert dots.min() > 1 - 1e-12


# ---- the commands ---------------------------------------------------------------------------

def test_graph_build_show_walk_from_the_command_line(tmp_path):
    graph_file = tmp_path / "g.json"
    done = run("graph", "build", FIXTURES / "07_01.amc", FIXTURES / "09_06.amc",
               "-o", graph_file, "--json")
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    assert summary["format"] == FORMAT and summary["mirrored_edges"] > 0
    per_clip = {c["clip"]: c for c in summary["per_clip"]}
    assert per_clip["07_01"]["nodes"] > 0 and per_clip["09_06"]["nodes"] == 0  # a run is no walk
    shown = run("graph", "show", graph_file)
    assert shown.returncode == 0 and "mirrored_edges" in shown.stdout and "09_06" in shown.stdout
    out = tmp_path / "walks" / "synth.amc"
    out.parent.mkdir()
    walked = run("graph", "walk", graph_file, "--seconds", "4", "--seed", "2", "-o", out,
                 "--json")
    assert walked.returncode == 0, walked.stderr
    result = json.loads(walked.stdout)
    assert result["frames"] == 480 and result["asf"].endswith("synth.asf")
    info = run("info", out, "--json")  # the ASF beside it is found by name
    assert info.returncode == 0 and json.loads(info.stdout)["frames"] == 480


def test_graph_commands_refuse_bad_input_without_a_traceback(tmp_path):
    not_graph = tmp_path / "not-a-graph.json"
    not_graph.write_text('{"hello": "world"}')
    for args in (("graph", "show", not_graph),
                 ("graph", "walk", not_graph, "-o", tmp_path / "x.amc"),
                 ("graph", "show", tmp_path / "missing.json"),
                 ("graph", "build", FIXTURES / "07_01.amc", "--threshold", "0.5",
                  "-o", tmp_path / "g.json")):
        done = run(*args)
        assert done.returncode != 0 and "Traceback" not in done.stderr
        assert done.stderr.startswith("bmsdb: error:")
    assert not (tmp_path / "g.json").exists()
    assert "no transitions under 0.5°" in done.stderr


def test_graph_over_the_whole_archive(tmp_path):
    from bmsdb.archive import Archive
    store = tmp_path / "archive"
    with Archive.init(store) as archive:
        assert archive.ingest([FIXTURES / "07_01.amc"]).ok
    graph_file = tmp_path / "g.json"
    done = run("--store", store, "graph", "build", "-o", graph_file, "--json")
    assert done.returncode == 0, done.stderr
    doc = json.loads(graph_file.read_text())
    assert doc["clips"][0]["name"] == "07_01" and doc["clips"][0]["archive"]
    out = tmp_path / "w.amc"
    walked = run("--store", store, "graph", "walk", graph_file, "--seconds", "2", "-o", out)
    assert walked.returncode == 0, walked.stderr
    assert bmsdb.read_clip(out, asf=FIXTURES / "07.asf").frames == 240


def test_clips_on_different_skeletons_make_no_graph(tmp_path, walk):
    from bmsdb.errors import SkeletonError
    from test_splice import skeleton_without
    lacking = bmsdb.read_clip(skeleton_without(tmp_path, "rthumb"))
    with pytest.raises(SkeletonError, match="rthumb"):
        build_motion_graph([walk, lacking])
