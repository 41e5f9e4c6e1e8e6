"""Acclaim ASF skeleton reader: text in, the ASF's own description
(:class:`AsfSkeleton`) and the source-neutral :class:`~bmsdb.skeleton.Skeleton` out."""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from ..errors import AsfError, SkeletonError
from ..rotations import euler_to_matrix
from ..skeleton import ROTATION_DOFS, TRANSLATION_DOFS, Skeleton
from ._text import decode_text, parse_float, read_bytes

INCH_M = 0.0254

_ROOT_CHANNELS = {"tx", "ty", "tz", "rx", "ry", "rz"}
#: No real skeleton has more; a cap keeps junk from taking time out of proportion.
MAX_BONES = 10_000

#: CMU's Acclaim bone names for the roles (the ASF format's own naming, used by
#: every CMU skeleton): the fact an ASF reader knows, so the model need not.
ACCLAIM_ROLES = {
    "root": "root", "spine": "lowerback", "spine_upper": "upperback", "chest": "thorax",
    "neck": "lowerneck", "neck_upper": "upperneck", "head": "head",
    **{f"{side}_{role}": f"{side[0]}{bone}" for side in ("left", "right") for role, bone in (
        ("clavicle", "clavicle"), ("shoulder", "humerus"), ("elbow", "radius"),
        ("wrist", "wrist"), ("hand", "hand"), ("fingers", "fingers"), ("thumb", "thumb"),
        ("hip", "femur"), ("knee", "tibia"), ("ankle", "foot"), ("toes", "toes"))},
}


@dataclass(frozen=True)
class Bone:
    """One ASF bone, in the file's own units (length in ASF units, angles in degrees)."""

    name: str
    id: int | None
    direction: tuple[float, float, float]
    length: float
    axis: tuple[float, float, float]
    axis_order: str
    dof: tuple[str, ...] = ()
    limits: tuple[tuple[float, float], ...] = ()


@dataclass(frozen=True)
class AsfSkeleton:
    """What an ASF file says, as it says it: bones (excluding the root) with
    their parents, units and root settings. Angles are stored in degrees whatever
    the ASF said; ``length_unit`` is the ASF ``:units length``. The model uses
    :meth:`to_skeleton`; this stays as the source, for writing and checks."""

    name: str
    bones: tuple[Bone, ...]
    parent_of: dict = field(hash=False)
    length_unit: float = 1.0
    mass_unit: float = 1.0
    angle_unit: str = "deg"
    version: str = "1.10"
    root_order: tuple[str, ...] = ("tx", "ty", "tz", "rx", "ry", "rz")
    root_axis: str = "xyz"
    root_position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    root_orientation: tuple[float, float, float] = (0.0, 0.0, 0.0)
    documentation: str = ""

    @cached_property
    def names(self) -> tuple[str, ...]:
        children: dict[str, list[str]] = {}
        for bone in self.bones:
            children.setdefault(self.parent_of[bone.name], []).append(bone.name)
        order, stack = [], ["root"]
        while stack:
            name = stack.pop()
            order.append(name)
            stack.extend(reversed(children.get(name, [])))
        return tuple(order)

    @cached_property
    def _by_name(self) -> dict[str, Bone]:
        return {b.name: b for b in self.bones}

    def bone(self, name: str) -> Bone:
        try:
            return self._by_name[name]
        except KeyError:
            raise SkeletonError(f"the skeleton has no bone {name!r}") from None

    @property
    def metres_per_unit(self) -> float:
        """ASF ``length 0.45`` means one unit is 1/0.45 inch (CMU convention)."""
        return INCH_M / self.length_unit

    def to_skeleton(self) -> Skeleton:
        """The source-neutral skeleton: bones as joints whose own rotation moves
        their own segment (``offset_frame="own"``), offsets ``length·direction``
        in metres, channel frames from ``axis``, rotations composed as the dofs
        are listed (``rx ry rz`` → ``Rz·Ry·Rx``), twins by CMU's l/r names,
        roles from :data:`ACCLAIM_ROLES`, the world's sagittal reflection on every
        joint."""
        names = self.names
        index = {n: k for k, n in enumerate(names)}
        offsets = np.zeros((len(names), 3))
        axes = np.empty((len(names), 3, 3))
        axes[0] = euler_to_matrix(np.radians(self.root_orientation), self.root_axis)
        channels = [self.root_order]
        for k, name in enumerate(names[1:], start=1):
            b = self._by_name[name]
            offsets[k] = np.asarray(b.direction) * b.length * self.metres_per_unit
            axes[k] = euler_to_matrix(np.radians(b.axis), b.axis_order)
            channels.append(b.dof)
        orders = tuple("".join(c[1] for c in reversed(ch) if c in ROTATION_DOFS) for ch in channels)
        twins = np.arange(len(names))
        for k, name in enumerate(names):
            if len(name) > 1 and name[0] in "lr":
                other = ("r" if name[0] == "l" else "l") + name[1:]
                twins[k] = index.get(other, k)
        return Skeleton(
            name=self.name, names=names,
            parents=[-1] + [index[self.parent_of[n]] for n in names[1:]],
            offsets=offsets, channels=tuple(channels), rotation_orders=orders, axes=axes,
            offset_frame="own", twins=twins,
            roles={r: b for r, b in ACCLAIM_ROLES.items() if b in index},
            metres_per_unit=self.metres_per_unit, unit=f"1/{self.length_unit:g} inch",
            up="y", rig="acclaim", source_format="asf", source=self)


def read_asf(path) -> Skeleton:
    """Read an ASF file into the neutral skeleton (its ASF description is
    ``skeleton.source``). Raises :class:`AsfError` naming the file and line."""
    path = os.fspath(path)
    text = decode_text(read_bytes(path, "ASF", AsfError), path, "ASF", AsfError)
    name = os.path.splitext(os.path.basename(path))[0]
    return parse_asf(text, path=path, name=name)


def parse_asf(text: str, path: str = "<asf>", name: str = "skeleton") -> Skeleton:
    """Parse ASF text into the neutral skeleton. ``path`` is only used in error messages."""
    return parse_asf_description(text, path, name).to_skeleton()


def parse_asf_description(text: str, path: str = "<asf>", name: str = "skeleton") -> AsfSkeleton:
    """Parse ASF text into what the file says (:class:`AsfSkeleton`)."""
    return _AsfParser(text, path, name).parse()


class _AsfParser:
    def __init__(self, text: str, path: str, name: str):
        self.lines = text.splitlines()
        self.path = path
        self.name = name
        self.pos = 0

    def fail(self, message: str, line: int | None = None):
        raise AsfError(message, file=self.path, line=line if line is not None else self.pos)

    def number(self, token: str, line: int, what: str, allow_inf: bool = False) -> float:
        return parse_float(token, self.path, line, AsfError, what, allow_inf)

    def numbers(self, tokens: list[str], count: int, line: int, what: str) -> tuple:
        if len(tokens) != count:
            self.fail(f"{what} needs {count} numbers, got {len(tokens)}", line)
        return tuple(self.number(t, line, what) for t in tokens)

    # Sections are ':keyword' lines; their bodies are the lines up to the next one.
    def parse(self) -> AsfSkeleton:
        info = {"units": {}, "root": None, "bones": None, "hierarchy": None,
                "version": "1.10", "name": self.name, "doc": []}
        current = None
        if not any(l.strip() for l in self.lines):
            raise AsfError("empty file: not an ASF skeleton", file=self.path, line=1)
        body: list[tuple[int, str]] = []
        sections: list[tuple[str, int, list[str], list[tuple[int, str]]]] = []
        begins = 0
        for n, raw in enumerate(self.lines, start=1):
            stripped = raw.strip()
            if not stripped or stripped.startswith("#"):
                continue
            if stripped[:5].lower() == "begin":
                begins += 1   # refuse junk with endless bones before parsing it all
                if begins > MAX_BONES + 1:
                    self.fail(f"more than {MAX_BONES} bones", n)
            if stripped.startswith(":"):
                tokens = stripped.split()
                body = []
                current = tokens[0][1:].lower()
                sections.append((current, n, tokens[1:], body))
            elif current is None:
                self.fail(f"text before the first ':section' line: {stripped[:40]!r}", n)
            else:
                body.append((n, stripped))
        for section, n, args, lines in sections:
            if section == "version":
                info["version"] = " ".join(args)
            elif section == "name":
                info["name"] = " ".join(args) or self.name
            elif section == "units":
                info["units"] = self.units(lines)
            elif section == "documentation":
                info["doc"] = [l for _, l in lines]
            elif section == "root":
                info["root"] = self.root(lines, n)
            elif section == "bonedata":
                info["bones"] = self.bonedata(lines, n)
            elif section == "hierarchy":
                info["hierarchy"] = (n, lines)
            else:
                self.fail(f"unknown section ':{section}'", n)
        for needed in ("root", "bones", "hierarchy"):
            if info[needed] is None:
                raise AsfError(f"no :{'bonedata' if needed == 'bones' else needed} section",
                               file=self.path, line=len(self.lines))
        parent_of = self.hierarchy(*info["hierarchy"], info["bones"])
        units = info["units"]
        angle = units.get("angle", "deg")
        bones = info["bones"]
        root = info["root"]
        if angle == "rad":  # keep degrees inside; the skeleton says which it read
            bones = [_bone_in_degrees(b) for b in bones]
            root["orientation"] = tuple(math.degrees(a) for a in root["orientation"])
        return AsfSkeleton(
            name=info["name"] if info["name"] != "VICON" else self.name,
            bones=tuple(bones), parent_of=parent_of,
            length_unit=units.get("length", 1.0), mass_unit=units.get("mass", 1.0),
            angle_unit=angle, version=info["version"],
            root_order=root["order"], root_axis=root["axis"],
            root_position=root["position"], root_orientation=root["orientation"],
            documentation="\n".join(info["doc"]))

    def units(self, lines) -> dict:
        out: dict = {}
        for n, line in lines:
            tokens = line.split()
            if len(tokens) != 2:
                self.fail(f"a unit line is 'name value', got {line[:60]!r}", n)
            key, value = tokens[0].lower(), tokens[1]
            if key == "angle":
                value = value.lower()
                if value not in ("deg", "rad"):
                    self.fail(f"angle unit must be deg or rad, got {value!r}", n)
                out["angle"] = value
            elif key in ("length", "mass"):
                number = self.number(value, n, f"unit {key}")
                if number <= 0:
                    self.fail(f"unit {key} must be positive, got {value}", n)
                out[key] = number
            else:
                self.fail(f"unknown unit {key!r}", n)
        return out

    def root(self, lines, start: int) -> dict:
        out = {"order": ("tx", "ty", "tz", "rx", "ry", "rz"), "axis": "xyz",
               "position": (0.0, 0.0, 0.0), "orientation": (0.0, 0.0, 0.0)}
        for n, line in lines:
            key, *args = line.split()
            key = key.lower()
            if key == "order":
                order = tuple(a.lower() for a in args)
                if not order or set(order) - _ROOT_CHANNELS or len(set(order)) != len(order):
                    self.fail(f"root order must list distinct TX TY TZ RX RY RZ, got {line!r}", n)
                out["order"] = order
            elif key == "axis":
                out["axis"] = self.axis_order(args[0] if len(args) == 1 else "", n)
            elif key == "position":
                out["position"] = self.numbers(args, 3, n, "root position")
            elif key == "orientation":
                out["orientation"] = self.numbers(args, 3, n, "root orientation")
            else:
                self.fail(f"unknown root field {key!r}", n)
        return out

    def axis_order(self, token: str, n: int) -> str:
        order = token.lower()
        if sorted(order) != ["x", "y", "z"]:
            self.fail(f"an axis order is a permutation of XYZ, got {token!r}", n)
        return order

    def bonedata(self, lines, start: int) -> list[Bone]:
        bones: list[Bone] = []
        block: list[tuple[int, str]] | None = None
        begin_line = start
        for n, line in lines:
            word = line.split()[0].lower()
            if word == "begin":
                if block is not None:
                    self.fail("'begin' inside a bone block (missing 'end')", n)
                block, begin_line = [], n
            elif word == "end":
                if block is None:
                    self.fail("'end' without 'begin'", n)
                bones.append(self.bone(block, begin_line))
                if len(bones) > MAX_BONES:
                    self.fail(f"more than {MAX_BONES} bones", n)
                block = None
            elif block is None:
                self.fail(f"bone data outside a begin/end block: {line[:40]!r}", n)
            else:
                block.append((n, line))
        if block is not None:
            self.fail("bone block not closed with 'end'", lines[-1][0] if lines else start)
        names = [b.name for b in bones]
        dup = {x for x in names if names.count(x) > 1} if len(names) < 2000 else set()
        if dup or len(set(names)) != len(names):
            self.fail(f"bone name defined twice: {', '.join(sorted(dup)) or '?'}", start)
        if "root" in names:
            self.fail("a bone may not be called 'root'", start)
        return bones

    def bone(self, block, begin: int) -> Bone:
        fields: dict = {}
        limits: list[tuple[float, float]] = []
        in_limits = False
        for n, line in block:
            tokens = line.split()
            key = tokens[0].lower()
            if key == "limits":
                in_limits = True
                tokens = tokens[1:]
            elif line.startswith("(") and in_limits:
                pass
            else:
                in_limits = False
            if in_limits:
                limits.extend(self.limit_pairs(" ".join(tokens), n))
                continue
            args = tokens[1:]
            if key == "id":
                try:
                    fields["id"] = int(args[0]) if len(args) == 1 else None
                except ValueError:
                    fields["id"] = None
                if fields["id"] is None:
                    self.fail(f"bone id must be an integer, got {line[:60]!r}", n)
            elif key == "name":
                if len(args) != 1:
                    self.fail(f"bone name must be one word, got {line!r}", n)
                fields["name"] = args[0]
            elif key == "direction":
                d = self.numbers(args, 3, n, "bone direction")
                norm = math.sqrt(sum(x * x for x in d))
                if norm == 0:
                    self.fail("bone direction is the zero vector", n)
                # ASF directions are unit vectors up to print precision; renormalise.
                fields["direction"] = tuple(x / norm for x in d)
            elif key == "length":
                if len(args) != 1:
                    self.fail(f"bone length is one number, got {line!r}", n)
                length = self.number(args[0], n, "bone length")
                if length < 0:
                    self.fail(f"bone length must not be negative, got {args[0]}", n)
                fields["length"] = length
            elif key == "axis":
                if len(args) != 4:
                    self.fail(f"axis is three angles and an order, got {line!r}", n)
                fields["axis"] = self.numbers(args[:3], 3, n, "bone axis")
                fields["axis_order"] = self.axis_order(args[3], n)
            elif key == "dof":
                dof = tuple(a.lower() for a in args)
                bad = [d for d in dof if d not in ROTATION_DOFS + TRANSLATION_DOFS + ("l",)]
                if bad or len(set(dof)) != len(dof):
                    self.fail(f"bad dof list {line!r}", n)
                if any(d not in ROTATION_DOFS for d in dof):
                    self.fail(f"translation dofs on bones are not supported: {line!r}", n)
                fields["dof"] = dof
            elif key == "bodymass" or key == "cofmass":
                continue
            else:
                self.fail(f"unknown bone field {key!r}", n)
        for needed in ("name", "direction", "length", "axis"):
            if needed not in fields:
                self.fail(f"bone block has no '{needed}'", begin)
        dof = fields.get("dof", ())
        if limits and len(limits) != len(dof):
            self.fail(f"bone {fields['name']}: {len(limits)} limits for {len(dof)} dofs",
                      block[-1][0])
        return Bone(name=fields["name"], id=fields.get("id"), direction=fields["direction"],
                    length=fields["length"], axis=fields["axis"],
                    axis_order=fields["axis_order"], dof=dof, limits=tuple(limits))

    def limit_pairs(self, text: str, n: int) -> list[tuple[float, float]]:
        pairs = []
        text = text.strip()
        while text:
            if not text.startswith("("):
                self.fail(f"limits are '(min max)' pairs, got {text[:40]!r}", n)
            close = text.find(")")
            if close < 0:
                self.fail(f"unclosed '(' in limits: {text[:40]!r}", n)
            inner = text[1:close].split()
            if len(inner) != 2:
                self.fail(f"a limit is '(min max)', got {text[:close + 1]!r}", n)
            lo, hi = (self.number(t, n, "limit", allow_inf=True) for t in inner)
            pairs.append((lo, hi))
            text = text[close + 1:].strip()
        return pairs

    def hierarchy(self, start: int, lines, bones: list[Bone]) -> dict:
        known = {b.name for b in bones}
        parent_of: dict[str, str] = {}
        inside = False
        for n, line in lines:
            tokens = line.split()
            if tokens[0].lower() == "begin" and len(tokens) == 1:
                inside = True
                continue
            if tokens[0].lower() == "end" and len(tokens) == 1:
                inside = False
                continue
            if not inside:
                self.fail(f"hierarchy line outside begin/end: {line[:40]!r}", n)
            parent, children = tokens[0], tokens[1:]
            if parent != "root" and parent not in known:
                self.fail(f"hierarchy names bone {parent!r}, which :bonedata lacks", n)
            for child in children:
                if child not in known:
                    self.fail(f"hierarchy names bone {child!r}, which :bonedata lacks", n)
                if child in parent_of:
                    self.fail(f"bone {child!r} has two parents", n)
                parent_of[child] = parent
        orphans = [b.name for b in bones if b.name not in parent_of]
        if orphans:
            self.fail(f"bones not in the hierarchy: {', '.join(orphans[:5])}", start)
        for bone in bones:  # every chain must reach the root: no cycles
            seen, name = set(), bone.name
            while name != "root":
                if name in seen:
                    self.fail(f"the hierarchy has a cycle through {name!r}", start)
                seen.add(name)
                name = parent_of[name]
        return parent_of


def _bone_in_degrees(b: Bone) -> Bone:
    return Bone(b.name, b.id, b.direction, b.length, tuple(math.degrees(a) for a in b.axis),
                b.axis_order, b.dof, tuple((math.degrees(lo), math.degrees(hi)) for lo, hi in b.limits))
