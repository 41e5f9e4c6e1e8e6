"""BVH documents as the neutral skeleton and motion, and any clip as a BVH document.

Reading (:func:`skeleton_of_document`, :func:`read_bvh_source`): joints, OFFSETs
and End Sites in metres (the unit guessed from the rest pose's size, or given),
channels in bmsdb's spelling, each joint's rotation the product of its rotation
channels in the order written (``Zrotation Xrotation Yrotation`` is Rz·Rx·Ry),
position channels replacing the OFFSET (as Blender and bvhio read them), the up
axis found from the posed body (a Z-up file's root is turned Y-up), and twins,
roles and mirror reflections from :mod:`bmsdb.rig` (names, rest pose, a rig
file, the built-in rigs). What was decided is kept in the options, and the
resolved rig as a rig file, so the archive rebuilds the same skeleton.

Writing (:func:`document_of_clip`): a BVH clip's own hierarchy and values; any
other clip (Acclaim) as a BVH hierarchy whose joints sit where its bones start,
with ``Zrotation Xrotation Yrotation`` channels decomposed from its rotations.
"""
from __future__ import annotations

import os

import numpy as np

from ..errors import ParameterError
from ..kinematics import (channel_layout, channel_values, global_rotations, joint_translations,
                          local_quaternions, root_translation)
from ..motion import Motion
from ..rig import RigSpec, parse_rig, resolve_rig, rig_text
from ..skeleton import ROTATION_CHANNELS, Skeleton
from .bvh import BvhDocument, BvhJoint, known_frame_rate, parse_bvh
from .formats import SourceRead
from ._text import read_bytes

#: bmsdb's channel names for BVH's
CHANNELS = {"Xposition": "tx", "Yposition": "ty", "Zposition": "tz",
            "Xrotation": "rx", "Yrotation": "ry", "Zrotation": "rz"}
BVH_CHANNELS = {v: k for k, v in CHANNELS.items()}
#: length units a BVH file may be in: name -> metres per unit
UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001, "inch": 0.0254}
#: a human's stature, in metres, to guess the unit from
STATURE_M = (0.8, 2.6)
_TURN_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])  # Rx(−90°)


def guess_unit(doc: BvhDocument) -> str:
    """The length unit whose stature fits a human: the stature taken as the longest
    path through the rest skeleton (head to foot, or arm span, which is about
    the same), OFFSETs and End Sites included."""
    span = _tree_diameter(doc)
    for unit in ("cm", "m", "inch", "mm"):
        if STATURE_M[0] <= span * UNITS[unit] <= STATURE_M[1]:
            return unit
    return "cm"  # the commonest; say so through the options, --unit overrides


def _tree_diameter(doc: BvhDocument) -> float:
    joints = doc.joints
    children: list[list[int]] = [[] for _ in joints]
    for k, j in enumerate(joints):
        if j.parent >= 0:
            children[j.parent].append(k)
    down = np.zeros(len(joints))  # longest path down from each joint
    best = 0.0
    for k in range(len(joints) - 1, -1, -1):
        tip = np.linalg.norm(joints[k].end_site) if joints[k].end_site is not None else 0.0
        arms = sorted([tip] + [down[c] + np.linalg.norm(joints[c].offset) for c in children[k]],
                      reverse=True) + [0.0]
        down[k] = arms[0]
        best = max(best, arms[0] + arms[1])
    return float(best)


def _joint_arrays(doc: BvhDocument, metres: float):
    names = tuple(j.name for j in doc.joints)
    parents = np.array([j.parent for j in doc.joints])
    offsets = np.array([j.offset for j in doc.joints], dtype=float) * metres
    ends = np.array([j.end_site if j.end_site is not None else (0.0, 0.0, 0.0)
                     for j in doc.joints], dtype=float) * metres
    channels = tuple(tuple(CHANNELS[c] for c in j.channels) for j in doc.joints)
    orders = tuple("".join(c[1] for c in ch if c in ROTATION_CHANNELS) for ch in channels)
    return names, parents, offsets, ends, channels, orders


def guess_up(skeleton: Skeleton, motion: Motion) -> str:
    """'y' or 'z': the axis along which the posed body is tallest, over a sample of
    frames (a standing, walking or dancing body is taller than wide or deep)."""
    take = np.linspace(0, motion.frames - 1, min(motion.frames, 30)).astype(int)
    values = motion.values[take]
    q = local_quaternions(skeleton, values, motion.layout, motion.angle_unit)
    from ..kinematics import forward_kinematics
    pos = forward_kinematics(skeleton, q, root_translation(skeleton, values, motion.layout),
                             joint_translations(skeleton, values, motion.layout))
    body = pos[:, 1:] if pos.shape[1] > 2 else pos  # a file root is often a marker on the floor
    extent = np.median(body.max(axis=1) - body.min(axis=1), axis=0)
    return "z" if extent[2] > 1.3 * extent[1] else "y"


def skeleton_of_document(doc: BvhDocument, name: str, *, unit: str | None = None,
                         up: str | None = None, rig=None, motion: Motion | None = None,
                         path: str | None = None) -> tuple[Skeleton, dict]:
    """The neutral skeleton of a BVH document, and the options that rebuild it
    (unit, up, rig file text). ``rig``: a rig file's text or a parsed
    :class:`~bmsdb.rig.RigSpec`; ``motion`` (optional) lets the up axis be found
    and the rig's ties be broken by the motion."""
    if unit is None:
        unit = guess_unit(doc)
    if unit not in UNITS:
        raise ParameterError(f"unknown length unit {unit!r}; choose one of {', '.join(UNITS)}",
                             file=path)
    names, parents, offsets, ends, channels, orders = _joint_arrays(doc, UNITS[unit])
    plain = Skeleton(name=name, names=names, parents=parents, offsets=offsets,
                     channels=channels, rotation_orders=orders, end_sites=ends,
                     metres_per_unit=UNITS[unit], unit=unit, source_format="bvh")
    if up is None:
        up = guess_up(plain, motion) if motion is not None and motion.frames else "y"
    if up not in ("y", "z"):
        raise ParameterError(f"the up axis is y or z, not {up!r}", file=path)
    world = _TURN_Z_UP if up == "z" else np.eye(3)
    spec = parse_rig(rig, path) if isinstance(rig, str) else rig
    ties = None
    if motion is not None and motion.frames:
        def ties():  # asked for only when the rest pose leaves a tie
            posed = plain.replace(world=world)
            take = np.linspace(0, motion.frames - 1, min(motion.frames, 200)).astype(int)
            return global_rotations(posed, local_quaternions(posed, motion.values[take],
                                                             motion.layout, motion.angle_unit))
    resolved = resolve_rig(names, parents, offsets, ends, spec, global_rotations=ties)
    skeleton = plain.replace(world=world, twins=resolved.twins, roles=resolved.roles,
                             reflections=resolved.reflections, root_frame=resolved.root_frame,
                             rig=resolved.name, up=up, source=_hierarchy_only(doc))
    # resolved.spec: the caller's rig file, else the built-in rig the names matched,
    # whose tables the stored skeleton needs too (its rig file names that rig)
    return skeleton, {"unit": unit, "up": up, "rig": rig_text(_settled(resolved, resolved.spec)),
                      "rig_name": resolved.name}


def _hierarchy_only(doc: BvhDocument) -> BvhDocument:
    """The document without its frames: what a skeleton keeps of its source."""
    return BvhDocument(doc.joints, doc.frame_time, np.zeros((0, doc.channel_count)),
                       doc.hierarchy_text)


def _settled(resolved, spec: RigSpec | None) -> RigSpec:
    """A rig file that gives the same rig again without the motion: the user's
    own entries, and every reflection the motion decided."""
    mirror = dict(spec.mirror) if spec is not None else {}
    for k, source in enumerate(resolved.mirror_source):
        if source == "motion":
            mirror[resolved.names[k]] = tuple(tuple(float(x) for x in row)
                                              for row in resolved.reflections[k])
    return RigSpec(name=resolved.name, roles=dict(spec.roles) if spec else {},
                   twins=dict(spec.twins) if spec else {}, mirror=mirror,
                   optional=tuple(spec.optional) if spec else ())


def motion_of_document(doc: BvhDocument, skeleton: Skeleton) -> Motion:
    return Motion(values=np.ascontiguousarray(doc.values, dtype=np.float64),
                  layout=channel_layout(skeleton), angle_unit="deg", first_frame=0,
                  extras={"frame_time": doc.frame_time})


def read_bvh_source(path: str, *, unit=None, up=None, rig=None, **ignored) -> SourceRead:
    """A BVH file as a :class:`~bmsdb.io.formats.SourceRead`. ``rig``: a rig
    file's path or text."""
    from .bvh import read_bvh
    doc = read_bvh(path)
    name = os.path.splitext(os.path.basename(path))[0]
    rig_source = _rig_source(rig)
    plain, _ = _plain(doc, name, unit, path)
    skeleton, options = skeleton_of_document(doc, name, unit=unit, up=up, rig=rig_source,
                                             motion=motion_of_document(doc, plain), path=path)
    return SourceRead(skeleton, motion_of_document(doc, skeleton),
                      known_frame_rate(doc.frame_time), "bvh", doc.hierarchy_text,
                      read_bytes(path, "BVH", ParameterError), options)


def _plain(doc, name, unit, path):
    unit = unit or guess_unit(doc)
    if unit not in UNITS:
        raise ParameterError(f"unknown length unit {unit!r}; choose one of {', '.join(UNITS)}",
                             file=path)
    names, parents, offsets, ends, channels, orders = _joint_arrays(doc, UNITS[unit])
    return Skeleton(name=name, names=names, parents=parents, offsets=offsets, channels=channels,
                    rotation_orders=orders, end_sites=ends, metres_per_unit=UNITS[unit]), unit


def _rig_source(rig):
    """A rig file path (read as text) or text as given, or None."""
    if rig is None or isinstance(rig, RigSpec):
        return rig
    text = os.fspath(rig)
    if "\n" not in text and os.path.exists(text):
        from ..errors import ParseError
        from ._text import decode_text
        data = read_bytes(text, "rig", ParseError)
        return decode_text(data, text, "rig", ParseError)
    return text


def bvh_skeleton_from_text(text: str, name: str, *, unit=None, up=None, rig=None,
                           **ignored) -> Skeleton:
    """Rebuild a stored BVH skeleton from its HIERARCHY text and read options."""
    doc = parse_bvh(text.rstrip() + "\nMOTION\nFrames: 0\nFrame Time: 1\n",
                    path=f"<stored skeleton {name}>")
    skeleton, _ = skeleton_of_document(doc, name, unit=unit, up=up, rig=rig)
    return skeleton


# ---- writing ---------------------------------------------------------------------------
def document_of_clip(clip) -> BvhDocument:
    """A BVH document of any clip: a BVH clip's own hierarchy and values (so it
    reads back identically), any other clip converted (see the module docstring)."""
    sk = clip.skeleton
    frame_time = 1.0 / clip.fps
    if sk.source_format == "bvh" and isinstance(sk.source, BvhDocument):
        stated = clip.motion.extras.get("frame_time")
        if stated and known_frame_rate(stated) == clip.fps:
            frame_time = stated
        return BvhDocument(sk.source.joints, frame_time, clip.motion.values,
                           sk.source.hierarchy_text)
    if sk.offset_frame == "parent" and np.allclose(sk.axes, np.eye(3)):
        return _converted(clip, frame_time, heads=sk.offsets, ends=sk.end_sites)
    # Acclaim: a bone's offset turns with its own rotation, so a BVH joint sits
    # where the bone starts (its parent's end) and the bone's own vector is the
    # offset of its children, or its End Site when it has none.
    heads = np.zeros_like(sk.offsets)
    for k in range(1, len(sk.names)):
        heads[k] = sk.offsets[sk.parents[k]]
    ends = np.where(np.array([not c for c in sk.children])[:, None], sk.offsets, 0.0)
    return _converted(clip, frame_time, heads=heads, ends=ends)


def _converted(clip, frame_time: float, heads: np.ndarray, ends: np.ndarray) -> BvhDocument:
    """A BVH hierarchy in centimetres over the clip's joints, root with 6 channels
    and every other joint with ZXY rotations, and the values that pose it."""
    sk = clip.skeleton
    cm = 100.0
    joints = []
    for k, name in enumerate(sk.names):
        rot = ("Zrotation", "Xrotation", "Yrotation")
        chans = (("Xposition", "Yposition", "Zposition") if k == 0 else ()) + rot
        end = tuple(float(x) for x in ends[k] * cm) if not sk.children[k] else None
        joints.append(BvhJoint(name, int(sk.parents[k]),
                               tuple(float(x) for x in (heads[k] * cm if k else (0, 0, 0))),
                               chans, end, 0))
    target = Skeleton(name=sk.name, names=sk.names, parents=sk.parents, offsets=heads,
                      channels=tuple(tuple(CHANNELS[c] for c in j.channels) for j in joints),
                      rotation_orders=tuple("zxy" for _ in joints), metres_per_unit=1 / cm)
    q = clip.quaternions.copy()
    offsets = np.broadcast_to(heads, (clip.frames,) + heads.shape).copy()
    offsets[:, 0] = clip.translation
    values = channel_values(target, q, offsets, channel_layout(target))
    return BvhDocument(tuple(joints), frame_time, values, "")


#: Digits after the point for values bmsdb computed (a clip of another format
#: converted): 1e-9 degrees or units, where repr would write 17 digits.
CONVERTED_PRECISION = 9


def write_bvh_clip(path, clip, **ignored) -> None:
    """Write a clip as BVH: a BVH clip's values exactly (repr), a converted one
    to :data:`CONVERTED_PRECISION` digits."""
    from .bvh import write_bvh
    exact = clip.skeleton.source_format == "bvh"
    write_bvh(path, document_of_clip(clip), None if exact else CONVERTED_PRECISION)
