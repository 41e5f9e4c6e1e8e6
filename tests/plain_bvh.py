"""The obvious BVH reader and forward kinematics: line by line, no tricks.

Tests compare bmsdb.io.bvh against the reader and bvhio/Blender against the
forward kinematics; the read benchmark can measure against the reader. Both
assume a well-formed file (they validate nothing).
"""
from __future__ import annotations

from plain_reader import _mul, _rot

POSITION_AXIS = {"Xposition": 0, "Yposition": 1, "Zposition": 2}


def plain_read_bvh(path):
    """Returns {"joints": [dict(name, parent, offset, channels, end_site, line)],
    "frame_time": float, "frames": [[float, ...], ...]} as the file writes them."""
    with open(path, encoding="utf-8", newline="") as fh:
        return plain_parse_bvh(fh.read())


def plain_parse_bvh(text):
    joints, stack = [], []        # stack: index of each open joint, None for an End Site
    frames, frame_time = [], None
    section = "hierarchy"
    for line_no, raw in enumerate(text.replace("\r\n", "\n").split("\n"), start=1):
        words = raw.split()
        if not words:
            continue
        if section == "frames":
            frames.append([float(w) for w in words])
        elif words[0] in ("ROOT", "JOINT"):
            parent = stack[-1] if stack else -1
            joints.append({"name": " ".join(words[1:]), "parent": parent, "offset": None,
                           "channels": (), "end_site": None, "line": line_no})
            stack.append(len(joints) - 1)
        elif words[0] == "End":
            stack.append(None)
        elif words[0] == "OFFSET":
            offset = tuple(float(w) for w in words[1:4])
            if stack[-1] is None:
                joints[stack[-2]]["end_site"] = offset
            else:
                joints[stack[-1]]["offset"] = offset
        elif words[0] == "CHANNELS":
            joints[stack[-1]]["channels"] = tuple(words[2:])
        elif words[0] == "}":
            stack.pop()
        elif words[0] == "Frame" and words[1] == "Time:":
            frame_time = float(words[2])
            section = "frames"
    return {"joints": joints, "frame_time": frame_time, "frames": frames}


# ---- forward kinematics -----------------------------------------------------------
def _apply(m, v):
    return [sum(m[i][k] * v[k] for k in range(3)) for i in range(3)]


def plain_local(joint, values):
    """(R, t) of one joint from its channel values (degrees, file units).

    R multiplies the rotation channels in the order written: "Zrotation
    Xrotation Yrotation" is Rz·Rx·Ry (column vectors). t is the OFFSET with
    each position channel replacing its coordinate (bvhio's rule, root included).
    """
    rotation = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
    translation = list(joint["offset"])
    for channel, value in zip(joint["channels"], values):
        if channel in POSITION_AXIS:
            translation[POSITION_AXIS[channel]] = value
        else:
            rotation = _mul(rotation, _rot(channel[0].lower(), value))
    return rotation, translation


def plain_world_positions(joints, frame):
    """World positions (file units) of every joint and end site for one frame.

    Returns (heads, end_sites): heads[j] = [x, y, z] of joint j;
    end_sites[j] = [x, y, z] or None. W_j = W_parent·[R_j | t_j].
    """
    world, heads, ends = [], [], []
    col = 0
    for joint in joints:
        values = frame[col:col + len(joint["channels"])]
        col += len(joint["channels"])
        rotation, translation = plain_local(joint, values)
        if joint["parent"] < 0:
            head, frame_rotation = translation, rotation
        else:
            parent_rotation = world[joint["parent"]]
            parent_head = heads[joint["parent"]]
            head = [p + d for p, d in zip(parent_head, _apply(parent_rotation, translation))]
            frame_rotation = _mul(parent_rotation, rotation)
        world.append(frame_rotation)
        heads.append(head)
        ends.append(None if joint["end_site"] is None else
                    [h + d for h, d in zip(head, _apply(frame_rotation, joint["end_site"]))])
    return heads, ends
