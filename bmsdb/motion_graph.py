"""Motion graphs: clips cut at their splice points, joined by transitions (also
into mirror images), pruned to the largest strongly connected component, and
random walks through them written back as AMC motion.

* **Nodes** are pieces of clip *variants*: a clip or, with ``mirrored``, its
  mirror image; node = (clip, mirrored, frames [start, end)).
* **Edges**: ``continue`` from a piece to the next piece of the same variant, and
  ``transition`` from the piece ending at frame i of A to the piece starting at
  frame j of B for every splice point (i → j) (:mod:`bmsdb.splice`). A splice
  point into B* also gives its mirror image, A* into B, so the variants of a
  mirrored graph come in pairs with the same transitions.
* **Pruning**: only the largest strongly connected component is kept (most
  nodes, then most frames), so a walk can go on for ever.
* **Synthesis** (:func:`synthesize`): the walk's segments are placed one after
  another; each is turned about the vertical and moved so that its root heading
  and horizontal position at the seam continue the outgoing segment's, and the
  two are blended over the matched window (slerp of every bone's rotation,
  lerp of the root position). The result is converted back to AMC channels of
  the graph's first clip's skeleton (Euler angles in each bone's dof order
  from ``M = Cᵀ·L·C``).

The graph file (:func:`save_graph`) is JSON with ``format`` =
``bmsdb-motion-graph`` and ``version`` = 1; it records its clips (name, AMC and
ASF paths or archive, fps, frames) so a walk can load them again.
"""
from __future__ import annotations

import json
import os
import shutil
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from .clip import Clip, find_asf
from .errors import (BmsdbError, NotFoundError, ParameterError,
                     ParseError, SkeletonError)
from .motion import Motion
from .versions import check_version, current
from .kinematics import mirror_states
from .rotations import (axis_quaternion, heading_angle, quaternion_multiply,
                        quaternion_to_matrix)
from .splice import (DEFAULT_MIN_JUMP_S, DEFAULT_MIN_SEPARATION_S, DEFAULT_THRESHOLD_DEG,
                     DEFAULT_WINDOW_S, check_compatible, clip_splice_points, frames_of)

FORMAT = "bmsdb-motion-graph"
VERSION = current(FORMAT)


# ---- the graph -------------------------------------------------------------------

@dataclass(frozen=True)
class ClipRecord:
    """Where a graph's clip comes from: a motion file (``path``, with its ``asf``
    for AMC) or an archive (``archive`` folder, clip ``name``). A clip of another
    rig than the graph's first is retargeted onto that one's skeleton
    (:mod:`bmsdb.retarget`): ``fps`` and ``frames`` are then the retargeted
    clip's, and ``retargeted_from`` holds the source's (``{"fps", "frames"}``;
    format version 2)."""

    name: str
    fps: float
    frames: int
    skeleton: str
    path: str | None = None
    asf: str | None = None
    archive: str | None = None
    retargeted_from: dict | None = None


@dataclass(frozen=True)
class Node:
    """Frames [start, end) of clip ``clip`` (index into the graph's clips), or of
    its mirror image."""

    id: int
    clip: int
    mirrored: bool
    start: int
    end: int

    @property
    def frames(self) -> int:
        return self.end - self.start


@dataclass(frozen=True)
class Edge:
    """``continue`` (the next piece of the same variant) or ``transition`` (a
    splice point, ``distance_deg`` its windowed distance)."""

    source: int
    target: int
    kind: str
    distance_deg: float | None = None


@dataclass
class MotionGraph:
    clips: list[ClipRecord]
    nodes: list[Node]
    edges: list[Edge]
    parameters: dict
    unpruned: dict = field(default_factory=dict)  # sizes before pruning

    @property
    def fps(self) -> float:
        return float(self.parameters["fps"])

    @property
    def half_window(self) -> int:
        return int(self.parameters["half_window"])

    def successors(self) -> list[list[Edge]]:
        out: list[list[Edge]] = [[] for _ in self.nodes]
        for e in self.edges:
            out[e.source].append(e)
        return out

    def summary(self) -> dict:
        """What ``bmsdb graph show`` prints."""
        changes_side = sum(1 for e in self.edges
                           if self.nodes[e.source].mirrored != self.nodes[e.target].mirrored)
        frames = sum(n.frames for n in self.nodes)
        per_clip = []
        for k, rec in enumerate(self.clips):
            mine = [n for n in self.nodes if n.clip == k]
            per_clip.append({"clip": rec.name, "nodes": len(mine),
                             "mirrored_nodes": sum(n.mirrored for n in mine),
                             "seconds": round(sum(n.frames for n in mine) / self.fps, 3)})
        return {"format": FORMAT, "version": VERSION, "clips": len(self.clips),
                "nodes": len(self.nodes), "edges": len(self.edges),
                "transitions": sum(e.kind == "transition" for e in self.edges),
                "mirrored_edges": changes_side, "seconds": round(frames / self.fps, 3),
                "fps": self.fps, "parameters": dict(self.parameters),
                "unpruned": dict(self.unpruned), "per_clip": per_clip}

    def to_dict(self) -> dict:
        return {"format": FORMAT, "version": VERSION, "parameters": dict(self.parameters),
                "unpruned": dict(self.unpruned),
                "clips": [asdict(c) for c in self.clips],
                "nodes": [{"id": n.id, "clip": n.clip, "mirrored": n.mirrored,
                           "start": n.start, "end": n.end} for n in self.nodes],
                "edges": [{"from": e.source, "to": e.target, "kind": e.kind,
                           "mirrored": self.nodes[e.source].mirrored != self.nodes[e.target].mirrored,
                           "distance_deg": e.distance_deg} for e in self.edges]}

    @classmethod
    def from_dict(cls, doc, file=None) -> "MotionGraph":
        """Check and read a graph document; ParseError says what is wrong."""
        def fail(message):
            raise ParseError(message, file=file)

        if not isinstance(doc, dict) or doc.get("format") != FORMAT:
            fail(f"not a bmsdb motion graph (no \"format\": \"{FORMAT}\")")
        check_version(FORMAT, doc.get("version"), file)
        try:
            params = dict(doc["parameters"])
            float(params["fps"]), int(params["half_window"])
            clips = [ClipRecord(name=str(c["name"]), fps=float(c["fps"]), frames=int(c["frames"]),
                                skeleton=str(c.get("skeleton", "")), path=c.get("path"),
                                asf=c.get("asf"), archive=c.get("archive"),
                                retargeted_from=_retargeted_from(c.get("retargeted_from")))
                     for c in doc["clips"]]
            nodes = [Node(int(n["id"]), int(n["clip"]), bool(n["mirrored"]), int(n["start"]),
                          int(n["end"])) for n in doc["nodes"]]
            edges = [Edge(int(e["from"]), int(e["to"]), str(e["kind"]),
                          None if e.get("distance_deg") is None else float(e["distance_deg"]))
                     for e in doc["edges"]]
        except (KeyError, TypeError, ValueError) as exc:
            fail(f"malformed motion graph: {type(exc).__name__} {exc}")
        for k, n in enumerate(nodes):
            if n.id != k or not 0 <= n.clip < len(clips) or not 0 <= n.start < n.end \
                    or n.end > clips[n.clip].frames:
                fail(f"malformed motion graph: node {k} does not fit its clip")
        for e in edges:
            if not (0 <= e.source < len(nodes) and 0 <= e.target < len(nodes)) or \
                    e.kind not in ("continue", "transition"):
                fail(f"malformed motion graph: edge {e.source} -> {e.target} ({e.kind})")
        return cls(clips, nodes, edges, params, dict(doc.get("unpruned") or {}))


def _retargeted_from(source) -> dict | None:
    if source is None:
        return None
    return {"fps": float(source["fps"]), "frames": int(source["frames"])}


def save_graph(graph: MotionGraph, path) -> None:
    """Write the graph as JSON, atomically (temporary name, then rename)."""
    path = os.fspath(path)
    tmp = f"{path}.tmp-{os.getpid()}"
    try:
        with open(tmp, "w") as fh:
            json.dump(graph.to_dict(), fh, indent=1)
            fh.write("\n")
        os.replace(tmp, path)
    except OSError as exc:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise BmsdbError(f"cannot write the graph: {exc.strerror}", file=path) from None


def load_graph(path) -> MotionGraph:
    path = os.fspath(path)
    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except FileNotFoundError:
        raise NotFoundError("no such graph file", file=path) from None
    except OSError as exc:
        raise BmsdbError(f"cannot read the graph: {exc.strerror}", file=path) from None
    try:
        doc = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        line = getattr(exc, "lineno", None)
        raise ParseError(f"not a bmsdb motion graph (not JSON: {exc})", file=path,
                         line=line) from None
    return MotionGraph.from_dict(doc, file=path)


# ---- clips of a graph ---------------------------------------------------------------

def record_of(clip: Clip, archive=None) -> ClipRecord:
    """How to find ``clip`` again: its archive, else its AMC file and ASF."""
    if archive is not None:
        return ClipRecord(clip.name, clip.fps, clip.frames, clip.skeleton.name,
                          archive=os.path.abspath(os.fspath(archive)))
    if clip.source is None:
        raise ParameterError("a clip in a motion graph must come from a file or an archive",
                             clip=clip.name)
    path = os.path.abspath(clip.source)
    try:
        asf = os.path.abspath(find_asf(path))
    except NotFoundError:
        asf = None
    return ClipRecord(clip.name, clip.fps, clip.frames, clip.skeleton.name, path=path, asf=asf)


# ---- building -----------------------------------------------------------------------

def build_motion_graph(clips: list[Clip], records: list[ClipRecord] | None = None, *,
                       mirrored: bool = True, window_s: float = DEFAULT_WINDOW_S,
                       threshold_deg: float = DEFAULT_THRESHOLD_DEG,
                       min_separation_s: float = DEFAULT_MIN_SEPARATION_S,
                       min_jump_s: float = DEFAULT_MIN_JUMP_S, top_per_pair: int | None = None,
                       joints="paper", metric: str = "paper", progress=None) -> MotionGraph:
    """Splice points between every pair of clips (each against itself too), the
    graph of their pieces, pruned to its largest strongly connected component.

    Raises ParameterError when no transition is under the threshold, or when
    nothing of the graph survives pruning.
    """
    if not clips:
        raise ParameterError("a motion graph needs at least one clip")
    for c in clips[1:]:
        check_compatible(clips[0], c)
    records = records if records is not None else [record_of(c) for c in clips]
    retargeted = [r.retargeted_from is not None for r in records]
    fps = clips[0].fps
    pairs = [(a, b) for a in range(len(clips)) for b in range(a, len(clips))]
    found = []  # (clip a, frame i, clip b, frame j, into the mirror, distance)
    for done, (a, b) in enumerate(pairs, start=1):
        for t in clip_splice_points(clips[a], clips[b], mirrored=mirrored, window_s=window_s,
                                    threshold_deg=threshold_deg,
                                    min_separation_s=min_separation_s, min_jump_s=min_jump_s,
                                    top=top_per_pair, joints=joints, metric=metric,
                                    footing=retargeted[a] or retargeted[b]):
            found.append((a, t.from_frame, b, t.to_frame, t.mirrored, t.distance_deg))
            if a != b:  # W_BA is W_AB transposed (also for the mirror: D(A, B*) = D(A*, B))
                found.append((b, t.to_frame, a, t.from_frame, t.mirrored, t.distance_deg))
        if progress:
            progress(done, len(pairs), f"{clips[a].name} × {clips[b].name}")
    if not found:
        raise ParameterError(f"no transitions under {threshold_deg:g}° between these clips; "
                             "raise --threshold or add clips")
    # from the clip (side False) into B or B*; with a mirror, the mirror image of
    # each transition too: from A* into B* or B
    transitions = [((a, False), i, (b, m), j, d) for a, i, b, j, m, d in found]
    if mirrored:
        transitions += [((a, True), i, (b, not m), j, d) for a, i, b, j, m, d in found]
    sides = (False, True) if mirrored else (False,)
    nodes, edges = graph_of_pieces([c.frames for c in clips], sides, transitions)
    params = {"fps": fps, "half_window": frames_of(window_s, fps, "the window") // 2,
              "window_s": window_s, "threshold_deg": threshold_deg,
              "min_separation_s": min_separation_s, "min_jump_s": min_jump_s,
              "top_per_pair": top_per_pair, "mirrored": mirrored,
              "joints": joints if isinstance(joints, str) else list(joints), "metric": metric,
              "root": "heading-free", "output_skeleton": records[0].name}
    unpruned = {"nodes": len(nodes), "edges": len(edges),
                "transitions": sum(e.kind == "transition" for e in edges)}
    nodes, edges = largest_component(nodes, edges)
    if not any(e.kind == "transition" for e in edges):
        raise ParameterError(f"the {unpruned['transitions']} transitions under "
                             f"{threshold_deg:g}° form no loop through the clips; raise "
                             "--threshold or add clips")
    return MotionGraph(list(records), nodes, edges, params, unpruned)


def graph_of_pieces(frames: list[int], sides, transitions) -> tuple[list[Node], list[Edge]]:
    """Nodes and edges from transitions ``((clip, side), i, (clip, side), j, d)``.

    Each variant (clip, side) of ``frames[clip]`` frames is cut at every i (a
    piece ends there) and every j (a piece starts there); consecutive pieces are
    joined by ``continue`` edges, transitions by ``transition`` edges (the
    lowest distance where two coincide).
    """
    cuts = {(c, s): {0, n} for c, n in enumerate(frames) for s in sides}
    for va, i, vb, j, _ in transitions:
        cuts[va].add(i)
        cuts[vb].add(j)
    nodes: list[Node] = []
    starting: dict = {}  # (variant, frame) -> node starting there
    ending: dict = {}    # (variant, frame) -> node ending there
    edges: dict = {}
    for (clip, side), points in cuts.items():
        points = sorted(points)
        for start, end in zip(points[:-1], points[1:]):
            node = Node(len(nodes), clip, side, start, end)
            if start > 0:
                edges[(nodes[-1].id, node.id, "continue")] = None
            nodes.append(node)
            starting[(clip, side), start] = node.id
            ending[(clip, side), end] = node.id
    for va, i, vb, j, d in transitions:
        key = (ending[va, i], starting[vb, j], "transition")
        if key not in edges or d < edges[key]:
            edges[key] = float(d)
    return nodes, [Edge(a, b, kind, d) for (a, b, kind), d in edges.items()]


def strongly_connected_components(n: int, successors: list[list[int]]) -> list[list[int]]:
    """Tarjan's algorithm, iterative (no recursion limit): components as lists of
    node indices, in the order they complete (a sink component first)."""
    index = [-1] * n
    low = [0] * n
    on_stack = [False] * n
    stack: list[int] = []
    components: list[list[int]] = []
    counter = 0
    for root in range(n):
        if index[root] != -1:
            continue
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack[root] = True
        work = [(root, 0)]  # (node, position in its successors)
        while work:
            v, k = work[-1]
            if k < len(successors[v]):
                work[-1] = (v, k + 1)
                u = successors[v][k]
                if index[u] == -1:
                    index[u] = low[u] = counter
                    counter += 1
                    stack.append(u)
                    on_stack[u] = True
                    work.append((u, 0))
                elif on_stack[u]:
                    low[v] = min(low[v], index[u])
                continue
            work.pop()
            if work:
                parent = work[-1][0]
                low[parent] = min(low[parent], low[v])
            if low[v] == index[v]:
                component = []
                while True:
                    u = stack.pop()
                    on_stack[u] = False
                    component.append(u)
                    if u == v:
                        break
                components.append(component)
    return components


def largest_component(nodes: list[Node], edges: list[Edge]) -> tuple[list[Node], list[Edge]]:
    """The largest strongly connected component (most nodes, then most frames),
    nodes renumbered 0.. in their old order; a component of one node counts only
    if it has an edge to itself."""
    successors = [[] for _ in nodes]
    for e in edges:
        successors[e.source].append(e.target)
    loops = {e.source for e in edges if e.source == e.target}
    best, best_key = [], (0, 0)
    for comp in strongly_connected_components(len(nodes), successors):
        if len(comp) == 1 and comp[0] not in loops:
            continue
        key = (len(comp), sum(nodes[k].frames for k in comp))
        if key > best_key:
            best, best_key = comp, key
    keep = sorted(best)
    new_id = {old: new for new, old in enumerate(keep)}
    kept_nodes = [Node(new_id[k], nodes[k].clip, nodes[k].mirrored, nodes[k].start,
                       nodes[k].end) for k in keep]
    kept_edges = [Edge(new_id[e.source], new_id[e.target], e.kind, e.distance_deg)
                  for e in edges if e.source in new_id and e.target in new_id]
    return kept_nodes, kept_edges


# ---- walking -------------------------------------------------------------------------

@dataclass(frozen=True)
class Segment:
    """Frames [start, end) of a clip variant played in one go."""

    clip: int
    mirrored: bool
    start: int
    end: int

    @property
    def frames(self) -> int:
        return self.end - self.start


def random_walk(graph: MotionGraph, frames: int, rng, min_play: int | None = None) -> list[Segment]:
    """A random walk of exactly ``frames`` frames: start at a random node, then at
    each node take one of its out-edges, each equally likely, until long enough.

    A transition is only taken once the current segment has played ``min_play``
    frames (default: the blend window, 2w + 1), unless there is no other way on,
    so seams do not pile up on each other. Nodes joined by ``continue`` edges
    merge into one segment; the last segment is cut to length.
    """
    if frames < 1:
        raise ParameterError(f"a walk needs at least one frame, got {frames}")
    if not graph.nodes:
        raise ParameterError("the motion graph has no nodes")
    min_play = 2 * graph.half_window + 1 if min_play is None else min_play
    successors = graph.successors()
    node = graph.nodes[int(rng.integers(len(graph.nodes)))]
    segments: list[Segment] = []
    current = Segment(node.clip, node.mirrored, node.start, node.end)
    total = node.frames
    while total < frames:
        out = successors[node.id]
        if not out:  # pruned graphs have none; a hand-made file might
            raise ParameterError(f"node {node.id} of the graph has no way on")
        if current.frames < min_play:
            out = [e for e in out if e.kind == "continue"] or out
        edge = out[int(rng.integers(len(out)))]
        node = graph.nodes[edge.target]
        if edge.kind == "continue":
            current = Segment(current.clip, current.mirrored, current.start, node.end)
        else:
            segments.append(current)
            current = Segment(node.clip, node.mirrored, node.start, node.end)
        total += node.frames
    segments.append(Segment(current.clip, current.mirrored, current.start,
                            current.end - (total - frames)))
    return segments


@dataclass(frozen=True)
class _Frames:
    """One clip variant on the output skeleton: local rotations (N, B, 4) in the
    output's bone order, root translation (N, 3) in metres, root heading (N,)
    radians, and the AMC channels (N, C) in the output layout (None when the
    variant has no channels of its own)."""

    q: np.ndarray
    translation: np.ndarray
    heading: np.ndarray
    channels: np.ndarray | None


def _variant_frames(clip: Clip, mirrored: bool, target) -> _Frames:
    """A clip (or its mirror image) seen on the output skeleton ``target``."""
    channels = None
    if mirrored and clip.skeleton.channel_mirror_exact():
        clip = clip.mirrored()
        mirrored = False
    q, t = clip.quaternions, clip.translation
    if mirrored:  # rotation-level mirror, for skeletons whose axes are not symmetric
        q = mirror_states(q, clip.skeleton.twin_index)
        t = t * np.array([-1.0, 1.0, 1.0])
    else:
        channels = _channels_in_layout(clip, target.layout)
    order = [clip.skeleton.index[n] for n in target.skeleton.names]
    scale = target.skeleton.height / clip.skeleton.height  # a taller body takes longer steps
    return _Frames(np.ascontiguousarray(q[:, order]), t * scale, heading_angle(q[:, 0]),
                   channels)


def _channels_in_layout(clip: Clip, layout) -> np.ndarray | None:
    cols = clip.motion.columns()
    parts = []
    for name, dofs in layout:
        own = dict(clip.motion.layout).get(name)
        if own != dofs:
            return None
        parts.append(clip.motion.values[:, cols[name]])
    values = np.concatenate(parts, axis=1)
    if clip.motion.angle_unit != "rad":
        return values
    degrees = values.copy()  # the references are in degrees, like amc_values
    col = 0
    for _, dofs in layout:
        for k, d in enumerate(dofs):
            if d in ("rx", "ry", "rz"):
                degrees[:, col + k] = np.degrees(values[:, col + k])
        col += len(dofs)
    return degrees


@dataclass(frozen=True)
class _Output:
    skeleton: object
    layout: tuple
    angle_unit: str
    asf_path: str | None


def synthesize(graph: MotionGraph, clips: list[Clip], segments: list[Segment], *,
               name: str = "walk") -> Clip:
    """The motion of a walk's segments as one clip on the skeleton of the graph's
    first clip: each segment aligned (heading and horizontal root position) to
    continue the previous one at the seam, blended with it over the graph's
    window (2w + 1 frames centred on the seam), then converted to AMC channels."""
    if not segments:
        raise ParameterError("nothing to synthesize: the walk has no segments")
    first = clips[0]
    out = _Output(first.skeleton, first.motion.layout, first.motion.angle_unit,
                  graph.clips[0].asf if graph.clips else None)
    sources: dict = {}

    def source(seg: Segment) -> _Frames:
        key = (seg.clip, seg.mirrored)
        if key not in sources:
            sources[key] = _variant_frames(clips[seg.clip], seg.mirrored, out)
        return sources[key]

    q, t, reference = _blend_segments(segments, source, graph.half_window)
    values = amc_values(out.skeleton, out.layout, q, t, reference)
    if out.angle_unit == "rad":
        values = _radians(values, out.layout)
    motion = Motion(values=values, layout=out.layout, angle_unit=out.angle_unit,
                    extras={"asf_header": out.asf_path} if out.asf_path else {})
    return Clip(name, out.skeleton, motion, graph.fps, None,
                {"synthesized_from": ", ".join(c.name for c in clips)})


def _radians(values, layout):
    values = values.copy()
    col = 0
    for _, dofs in layout:
        for k, d in enumerate(dofs):
            if d in ("rx", "ry", "rz"):
                values[:, col + k] = np.radians(values[:, col + k])
        col += len(dofs)
    return values


def _blend_segments(segments, source, w):
    """Output rotations (T, B, 4), root translation (T, 3) m and reference channels
    (T, C) (NaN where none) of the segments placed end to end.

    Segment s starts at output frame p_s. It is written over [p_s − w, p_{s+1} + w]
    and mixed into what is there with weight α rising smoothly over the first
    2w + 1 of those frames (then 1): so each seam is a blend over the window that
    matched, and a segment shorter than the window blends with both neighbours.
    """
    starts = np.cumsum([0] + [s.frames for s in segments])
    total = int(starts[-1])
    first = source(segments[0])
    q = np.empty((total,) + first.q.shape[1:])
    t = np.empty((total, 3))
    ref = np.full((total, first.channels.shape[1] if first.channels is not None else 0), np.nan)
    heading, anchor, target = 0.0, np.zeros(3), np.zeros(3)  # the first segment stays put
    for s, seg in enumerate(segments):
        src = source(seg)
        p = int(starts[s])
        if s > 0:
            heading, anchor, target = _seam_alignment(segments[s - 1], prev_src, prev_align,
                                                      seg, src)
        lo = p if s == 0 else max(0, p - w)
        hi = total if s == len(segments) - 1 else min(total, int(starts[s + 1]) + w + 1)
        frames = seg.start + np.arange(lo, hi) - p
        seg_q, seg_t = _aligned(src, frames, heading, anchor, target)
        alpha = np.ones(hi - lo) if s == 0 else _ramp(np.arange(lo, hi) - (p - w), w)
        mix = np.flatnonzero(alpha < 1.0)  # the seam's window; after it the segment alone
        under_q, under_t = q[lo + mix], t[lo + mix]  # what the seam blends from
        q[lo:hi] = seg_q
        t[lo:hi] = seg_t
        if mix.size:
            a = alpha[mix]
            q[lo + mix] = slerp(under_q, seg_q[mix], a)
            before = lo + mix[0] - 1  # the frame the blended path steps on from
            if before >= 0 and frames[mix[0]] >= 1:
                start_from = (t[before], src_before(src, frames[mix[0]] - 1, heading, anchor,
                                                    target))
            else:
                start_from = None
            t[lo + mix] = _blend_root_path(under_t, seg_t[mix], a, start_from)
            # the segment goes on from where the blend left its root
            drift = t[lo + mix[-1]] - seg_t[mix[-1]]
            drift[1] = 0.0
            t[lo + mix[-1] + 1:hi] += drift
            target = target + drift
        if src.channels is not None and ref.shape[1] == src.channels.shape[1]:
            dominant = alpha >= 0.5
            ref[lo:hi][dominant] = src.channels[frames[dominant]]
        prev_src, prev_align = src, (heading, anchor, target)
    return q, t, (ref if ref.shape[1] else None)


def _blend_root_path(under, over, alpha, start_from=None):
    """Root positions over a seam's window (K, 3): heights blended as positions
    (each clip keeps its floor), the horizontal path by blending the two paths'
    per-frame steps and adding them up, so no step is longer than the longer of
    the two clips' own steps at that frame. ``start_from``: (the output's root
    and the incoming clip's, one frame before the window), to step from there."""
    out = (1.0 - alpha)[:, None] * under + alpha[:, None] * over
    steps = (1.0 - alpha[1:])[:, None] * np.diff(under, axis=0) + \
        alpha[1:, None] * np.diff(over, axis=0)
    first = out[0].copy()
    if start_from is not None:
        out_before, over_before = start_from
        # the stream itself was the outgoing path up to here: its step is under's
        first = out_before + (1.0 - alpha[0]) * (under[0] - out_before) + \
            alpha[0] * (over[0] - over_before)
    for axis in (0, 2):
        out[0, axis] = first[axis]
        out[1:, axis] = first[axis] + np.cumsum(steps[:, axis])
    return out


def src_before(src, frame, heading, anchor, target):
    """The incoming clip's root, placed, at one source frame: (3,)."""
    return _place(src.translation[frame:frame + 1], heading, anchor, target)[0]


def _ramp(k, w):
    """Blend weight at offset k from the start of a seam's window of 2w + 1 frames:
    smoothstep of (k + 1)/(2w + 2), so neither end is exactly 0 or 1; 1 after."""
    x = np.clip((np.asarray(k, dtype=np.float64) + 1.0) / (2.0 * w + 2.0), 0.0, 1.0)
    out = x * x * (3.0 - 2.0 * x)
    out[np.asarray(k) > 2 * w] = 1.0
    return out


def _seam_alignment(prev: Segment, prev_src: _Frames, prev_align, seg: Segment, src: _Frames):
    """Heading offset and translation that make frame ``seg.start`` of the incoming
    variant face and stand where frame ``prev.end`` of the outgoing one (as placed)
    does: the pair the splice point matched."""
    i, j = prev.end, seg.start
    h_prev, anchor_prev, target_prev = prev_align
    heading = h_prev + prev_src.heading[i] - src.heading[j]
    where = _place(prev_src.translation[i:i + 1], h_prev, anchor_prev, target_prev)[0]
    return heading, src.translation[j].copy(), where


def _place(translation, heading, anchor, target):
    """Turn root positions about the vertical through ``anchor`` by ``heading``
    and move ``anchor`` to ``target`` horizontally; heights stay. (K, 3) -> (K, 3)."""
    c, s = np.cos(heading), np.sin(heading)
    d = translation - anchor
    out = translation.copy()
    out[:, 0] = target[0] + c * d[:, 0] + s * d[:, 2]   # Ry(heading)·d
    out[:, 2] = target[2] - s * d[:, 0] + c * d[:, 2]
    return out


def _aligned(src: _Frames, frames, heading, anchor, target):
    q = src.q[frames].copy()
    q[:, 0] = quaternion_multiply(axis_quaternion("y", heading), q[:, 0])
    return q, _place(src.translation[frames], heading, anchor, target)


def slerp(q0, q1, alpha) -> np.ndarray:
    """Spherical interpolation of unit quaternions, the shorter way (q ≡ −q).
    q0, q1 (K, ..., 4), alpha (K,) in [0, 1] -> (K, ..., 4)."""
    q0 = np.asarray(q0, dtype=np.float64)
    q1 = np.asarray(q1, dtype=np.float64)
    a = np.asarray(alpha, dtype=np.float64).reshape((-1,) + (1,) * (q0.ndim - 2))
    dot = np.sum(q0 * q1, axis=-1)
    q1 = np.where((dot < 0)[..., None], -q1, q1)
    dot = np.clip(np.abs(dot), 0.0, 1.0)
    theta = np.arccos(dot)
    sin = np.sin(theta)
    close = sin < 1e-9  # (nearly) the same rotation: linear is exact enough
    safe = np.where(close, 1.0, sin)
    w0 = np.where(close, 1.0 - a, np.sin((1.0 - a) * theta) / safe)
    w1 = np.where(close, a, np.sin(a * theta) / safe)
    out = w0[..., None] * q0 + w1[..., None] * q1
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


# ---- rotations back to AMC channels ----------------------------------------------------

_AXES = "xyz"


def euler_from_matrix(m, order: str) -> tuple[np.ndarray, np.ndarray]:
    """Fixed-axis Euler angles (radians) of rotation matrices, for a 3-axis
    ``order`` whose first axis acts first (``"xyz"``: M = Rz(c)·Ry(b)·Rx(a)).

    Returns (principal, alternate), each (..., 3): the principal solution has
    the middle angle in [−90°, 90°]; the alternate is (a + π, π − b, c + π), the
    same rotation. At gimbal lock (middle angle ±90°) the first angle is 0.
    m (..., 3, 3)."""
    p, q, r = (_AXES.index(a) for a in order)
    # +1 for the cyclic orders xyz, yzx, zxy, −1 for the others
    parity = 1.0 if (q - p) % 3 == 1 else -1.0
    m = np.asarray(m, dtype=np.float64)
    b = np.arcsin(np.clip(-parity * m[..., r, p], -1.0, 1.0))
    a = np.arctan2(parity * m[..., r, q], m[..., r, r])
    c = np.arctan2(parity * m[..., q, p], m[..., p, p])
    # gimbal lock (middle angle ±90°): only a ∓ c is defined; take a = 0 and read c
    # from the middle axis' column, M·e_q = R_r(c)·e_q
    locked = np.hypot(m[..., r, q], m[..., r, r]) < 1e-9
    if np.any(locked):
        a = np.where(locked, 0.0, a)
        c = np.where(locked, np.arctan2(-parity * m[..., p, q], m[..., q, q]), c)
    principal = np.stack([a, b, c], axis=-1)
    alternate = np.stack([a + np.pi, np.pi - b, c + np.pi], axis=-1)
    return principal, alternate


def _nearest_turn(angles_deg, reference_deg):
    """Each angle moved by whole turns to lie nearest its reference (NaN: none)."""
    shift = np.round((reference_deg - angles_deg) / 360.0) * 360.0
    return angles_deg + np.where(np.isnan(shift), 0.0, shift)


def _wrapped(angles_deg):
    return (angles_deg + 180.0) % 360.0 - 180.0


def bone_angles(mq, axes: str, reference=None) -> np.ndarray:
    """AMC angles in degrees for a bone with rotation dofs ``axes`` (in the order
    listed, e.g. "xyz", "xz", "y") from its rotations ``M`` as quaternions (K, 4).

    Three axes: of the two Euler solutions, the one nearer the reference
    (K, 3) (e.g. the source clip's own values), each angle moved by whole turns
    to lie nearest it. One axis: the twist about it (swing-twist), exact for any
    rotation about that axis. Two axes: the missing axis is put in the middle of
    the order and its angle dropped, exact for rotations the dofs can make and
    close for small departures (a blend, another skeleton's rotation)."""
    mq = np.asarray(mq, dtype=np.float64)
    reference = None if reference is None else np.asarray(reference, dtype=np.float64)
    if len(axes) == 1:
        i = 1 + _AXES.index(axes)
        angles = _wrapped(np.degrees(2.0 * np.arctan2(mq[..., i], mq[..., 0])))[..., None]
    elif len(axes) == 2:
        middle = next(a for a in _AXES if a not in axes)
        principal, _ = euler_from_matrix(quaternion_to_matrix(mq), axes[0] + middle + axes[1])
        angles = _wrapped(np.degrees(principal[..., [0, 2]]))
    elif len(axes) == 3:
        principal, alternate = (_wrapped(np.degrees(x))
                                for x in euler_from_matrix(quaternion_to_matrix(mq), axes))
        if reference is None:
            return principal
        first = _nearest_turn(principal, reference)
        second = _nearest_turn(alternate, reference)
        worse = np.nansum(np.abs(second - reference), axis=-1) < \
            np.nansum(np.abs(first - reference), axis=-1)
        return np.where(worse[..., None], second, first)
    else:
        raise SkeletonError(f"a bone has {len(axes)} rotation dofs ({axes}); AMC allows 1 to 3")
    return angles if reference is None else _nearest_turn(angles, reference)


def amc_values(skeleton, layout, q, translation_m, reference=None) -> np.ndarray:
    """AMC channel values (degrees, ASF length units) of local rotations
    ``L`` (T, B, 4) in ``skeleton.names`` order and root translation (T, 3) m.

    Each bone's dof rotation is ``M = Cᵀ·L·C`` (as a quaternion (w, Cᵀ·v)). Bone
    angles follow ``reference`` (T, C) channels where given (NaN: none). The
    root's angles follow the previous frame instead, since turning a segment
    about the vertical changes its Euler angles and the file should stay smooth.
    """
    total = q.shape[0]
    columns = sum(len(d) for _, d in layout)
    out = np.zeros((total, columns))
    col = 0
    for name, dofs in layout:
        b = skeleton.index[name]
        rot = [k for k, d in enumerate(dofs) if d in ("rx", "ry", "rz")]
        for k, d in enumerate(dofs):
            if d in ("tx", "ty", "tz"):
                out[:, col + k] = translation_m[:, "xyz".index(d[1])] / skeleton.metres_per_unit
            elif d not in ("rx", "ry", "rz") and reference is not None:
                out[:, col + k] = np.nan_to_num(reference[:, col + k])  # e.g. a length dof
        if rot:
            c = skeleton.axis_matrices[b]
            mq = np.concatenate([q[:, b, :1], q[:, b, 1:] @ c], axis=1)  # (w, Cᵀ·v)
            axes = "".join(dofs[k][1] for k in rot)
            cols = [col + k for k in rot]
            if name == "root":
                angles = _smooth_angles(mq, axes, None if reference is None
                                        else reference[0, cols])
            else:
                angles = bone_angles(mq, axes, None if reference is None else reference[:, cols])
            out[:, cols] = angles
        col += len(dofs)
    return out


def _smooth_angles(mq, axes, first_reference):
    """Angles of a 3-dof rotation that change as little as possible from frame to
    frame: each frame takes the Euler solution (and whole turns) nearest the
    previous frame's angles; the first frame's nearest ``first_reference``."""
    if len(axes) != 3:
        return bone_angles(mq, axes, None)
    principal, alternate = (_wrapped(np.degrees(x)).tolist()
                            for x in euler_from_matrix(quaternion_to_matrix(mq), axes))
    ref = None if first_reference is None or np.any(np.isnan(first_reference)) \
        else [float(x) for x in first_reference]
    out = []
    for p, a in zip(principal, alternate):
        if ref is None:
            ref = p
        best, best_cost = None, None
        for option in (p, a):
            moved = [x + 360.0 * round((r - x) / 360.0) for x, r in zip(option, ref)]
            cost = sum(abs(x - r) for x, r in zip(moved, ref))
            if best_cost is None or cost < best_cost:
                best, best_cost = moved, cost
        out.append(best)
        ref = best
    return np.array(out).reshape(len(out), 3)


# ---- the whole job ----------------------------------------------------------------------

def walk(graph: MotionGraph, clips: list[Clip], seconds: float, *, seed: int | None = None,
         name: str = "walk") -> tuple[Clip, list[Segment]]:
    """A random walk of ``seconds`` through the graph, synthesized: (clip, segments)."""
    if not (np.isfinite(seconds) and seconds > 0):
        raise ParameterError(f"the walk's length must be a positive number of seconds, "
                             f"got {seconds!r}")
    frames = max(1, int(round(seconds * graph.fps)))
    segments = random_walk(graph, frames, np.random.default_rng(seed))
    return synthesize(graph, clips, segments, name=name), segments


def _asf_beside(asf, amc_out) -> str | None:
    """Copy the skeleton next to the AMC under the AMC's stem, unless a file is
    there already; the path bmsdb will find, or None when it has no ASF file."""
    amc_out = Path(os.fspath(amc_out))
    target = amc_out.with_suffix(".asf")
    if target.exists():
        return os.fspath(target)
    if asf is None or not os.path.exists(asf):
        return None
    try:
        shutil.copyfile(asf, target)
    except OSError as exc:
        raise BmsdbError(f"cannot copy the skeleton beside the walk: {exc.strerror}",
                         file=target) from None
    return os.fspath(target)
