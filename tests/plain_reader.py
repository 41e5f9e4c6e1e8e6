"""The obvious reference reader: line by line, no tricks, no validation beyond
what it needs. Tests compare bmsdb's readers and kinematics against it, and the
read benchmark measures against it."""
from __future__ import annotations

import math


def plain_read_asf(path):
    """Returns {name: dict(direction, length, axis, dof)}, hierarchy {child: parent},
    and the length unit."""
    bones, parent, unit = {}, {}, 1.0
    section, current = None, None
    for raw in open(path, encoding="latin-1"):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        if line.startswith(":"):
            section = line.split()[0]
            continue
        words = line.split()
        if section == ":units" and words[0] == "length":
            unit = float(words[1])
        elif section == ":bonedata":
            if words[0] == "begin":
                current = {"dof": []}
            elif words[0] == "end":
                bones[current["name"]] = current
            elif words[0] == "name":
                current["name"] = words[1]
            elif words[0] == "direction":
                d = [float(w) for w in words[1:4]]
                norm = math.sqrt(sum(x * x for x in d))  # a direction is a unit vector
                current["direction"] = [x / norm for x in d]
            elif words[0] == "length":
                current["length"] = float(words[1])
            elif words[0] == "axis":
                current["axis"] = [float(w) for w in words[1:4]]
            elif words[0] == "dof":
                current["dof"] = words[1:]
        elif section == ":hierarchy" and words[0] not in ("begin", "end"):
            for child in words[1:]:
                parent[child] = words[0]
    return bones, parent, unit


def plain_read_amc(path):
    """Returns a list of frames, each {bone: [floats]}."""
    frames = []
    for raw in open(path, encoding="latin-1"):
        line = raw.strip()
        if not line or line.startswith("#") or line.startswith(":"):
            continue
        words = line.split()
        if len(words) == 1 and words[0].isdigit():
            frames.append({})
        else:
            frames[-1][words[0]] = [float(w) for w in words[1:]]
    return frames


def _rot(axis, deg):
    a = math.radians(deg)
    c, s = math.cos(a), math.sin(a)
    if axis == "x":
        return [[1, 0, 0], [0, c, -s], [0, s, c]]
    if axis == "y":
        return [[c, 0, s], [0, 1, 0], [-s, 0, c]]
    return [[c, -s, 0], [s, c, 0], [0, 0, 1]]


def _mul(a, b):
    return [[sum(a[i][k] * b[k][j] for k in range(3)) for j in range(3)] for i in range(3)]


def _t(a):
    return [[a[j][i] for j in range(3)] for i in range(3)]


def plain_quaternion(m):
    """Shepperd's method, written out once more, w >= 0."""
    tr = m[0][0] + m[1][1] + m[2][2]
    cands = [tr, m[0][0], m[1][1], m[2][2]]
    k = cands.index(max(cands))
    if k == 0:
        r = math.sqrt(1 + tr); s = 0.5 / r
        q = [0.5 * r, (m[2][1] - m[1][2]) * s, (m[0][2] - m[2][0]) * s, (m[1][0] - m[0][1]) * s]
    elif k == 1:
        r = math.sqrt(1 + m[0][0] - m[1][1] - m[2][2]); s = 0.5 / r
        q = [(m[2][1] - m[1][2]) * s, 0.5 * r, (m[0][1] + m[1][0]) * s, (m[0][2] + m[2][0]) * s]
    elif k == 2:
        r = math.sqrt(1 - m[0][0] + m[1][1] - m[2][2]); s = 0.5 / r
        q = [(m[0][2] - m[2][0]) * s, (m[0][1] + m[1][0]) * s, 0.5 * r, (m[1][2] + m[2][1]) * s]
    else:
        r = math.sqrt(1 - m[0][0] - m[1][1] + m[2][2]); s = 0.5 / r
        q = [(m[1][0] - m[0][1]) * s, (m[0][2] + m[2][0]) * s, (m[1][2] + m[2][1]) * s, 0.5 * r]
    if q[0] < 0:
        q = [-v for v in q]
    return q


def plain_local_matrix(bone, values):
    """L = C·M·Cᵀ for one bone of plain_read_asf and its AMC values (degrees)."""
    c = _mul(_rot("z", bone["axis"][2]), _mul(_rot("y", bone["axis"][1]), _rot("x", bone["axis"][0])))
    m = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
    for dof, v in zip(bone["dof"], values):
        m = _mul(_rot(dof[1], v), m)
    return _mul(c, _mul(m, _t(c)))


def plain_root_matrix(values):
    """The root's rotation from TX TY TZ RX RY RZ values: Rz·Ry·Rx."""
    rx, ry, rz = values[3:6]
    return _mul(_rot("z", rz), _mul(_rot("y", ry), _rot("x", rx)))


def plain_positions(bones, parent, unit, frame):
    """Bone end positions in metres for one frame of plain_read_amc."""
    scale = 0.0254 / unit
    root = frame["root"]
    world = {"root": plain_root_matrix(root)}
    pos = {"root": [root[0] * scale, root[1] * scale, root[2] * scale]}
    pending = list(bones)
    while pending:
        for name in list(pending):
            p = parent[name]
            if p not in world:
                continue
            local = plain_local_matrix(bones[name], frame.get(name, []))
            world[name] = _mul(world[p], local)
            v = [d * bones[name]["length"] * scale for d in bones[name]["direction"]]
            w = world[name]
            pos[name] = [pos[p][i] + sum(w[i][k] * v[k] for k in range(3)) for i in range(3)]
            pending.remove(name)
    return pos
