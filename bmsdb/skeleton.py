"""The skeleton model: bones, hierarchy, rest frames, joint sets and left/right twins.

A :class:`Skeleton` is what an ASF file says, in a form the kinematics can use:
bones in parent-before-child order with ``root`` at index 0, each with its rest
direction (a world unit vector), length in metres, axis matrix ``C`` and degrees
of freedom. It holds no motion.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from .errors import ParameterError, SkeletonError
from .rotations import SAGITTAL, euler_to_matrix

INCH_M = 0.0254
ROTATION_DOFS = ("rx", "ry", "rz")
TRANSLATION_DOFS = ("tx", "ty", "tz")

#: Named joint sets (DESIGN.md §3). ``paper`` is the paper's 15 joints.
JOINT_SETS: dict[str, tuple[str, ...]] = {
    "paper": ("root", "lowerback", "upperback", "thorax", "lowerneck", "upperneck",
              "head", "lfemur", "rfemur", "ltibia", "rtibia", "lhumerus", "rhumerus",
              "lradius", "rradius"),
    "spine": ("lowerback", "upperback", "thorax", "lowerneck", "upperneck", "head"),
    "legs": ("lfemur", "ltibia", "lfoot", "ltoes", "rfemur", "rtibia", "rfoot", "rtoes"),
    "arms": ("lclavicle", "lhumerus", "lradius", "lwrist", "lhand", "lfingers", "lthumb",
             "rclavicle", "rhumerus", "rradius", "rwrist", "rhand", "rfingers", "rthumb"),
}
#: ``all``: every bone that rotates (root included), resolved per skeleton.
JOINT_SET_NAMES = ("paper", "all", "spine", "legs", "arms")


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
class Skeleton:
    """An Acclaim skeleton.

    ``bones`` excludes the root; ``names`` is ``("root",) + bone names`` in an
    order where every parent comes before its children; ``parents[k]`` is the
    index in ``names`` of bone k's parent (−1 for the root). Angles are stored in
    degrees whatever the ASF said; ``length_unit`` is the ASF ``:units length``.
    """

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

    # ---- structure -------------------------------------------------------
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
    def index(self) -> dict[str, int]:
        return {name: k for k, name in enumerate(self.names)}

    @cached_property
    def parents(self) -> np.ndarray:
        return np.array([-1] + [self.index[self.parent_of[n]] for n in self.names[1:]])

    def bone(self, name: str) -> Bone:
        for bone in self.bones:
            if bone.name == name:
                return bone
        raise SkeletonError(f"the skeleton has no bone {name!r}")

    @cached_property
    def _bone_by_name(self) -> dict[str, Bone]:
        return {b.name: b for b in self.bones}

    def dof_of(self, name: str) -> tuple[str, ...]:
        """The channels of a bone in AMC order (the root's come from ``order``)."""
        return self.root_order if name == "root" else self._bone_by_name[name].dof

    @cached_property
    def rotating(self) -> tuple[str, ...]:
        """Bones with at least one rotational degree of freedom, root first."""
        return tuple(n for n in self.names
                     if any(d in ROTATION_DOFS for d in self.dof_of(n)))

    # ---- geometry (SI units, world-aligned rest frame) -------------------
    @property
    def metres_per_unit(self) -> float:
        """ASF ``length 0.45`` means one unit is 1/0.45 inch (CMU convention)."""
        return INCH_M / self.length_unit

    @cached_property
    def offsets(self) -> np.ndarray:
        """Rest vector ``length·direction`` of every bone in metres, (B, 3); root 0."""
        out = np.zeros((len(self.names), 3))
        for k, name in enumerate(self.names[1:], start=1):
            b = self._bone_by_name[name]
            out[k] = np.asarray(b.direction) * b.length * self.metres_per_unit
        return out

    @cached_property
    def axis_matrices(self) -> np.ndarray:
        """Axis matrices C (B, 3, 3): the bone's local frame in the world rest frame."""
        angles, orders = [self.root_orientation], [self.root_axis]
        for name in self.names[1:]:
            b = self._bone_by_name[name]
            angles.append(b.axis)
            orders.append(b.axis_order)
        out = np.empty((len(self.names), 3, 3))
        for k, (a, order) in enumerate(zip(angles, orders)):
            out[k] = euler_to_matrix(np.radians(a), order)
        return out

    @cached_property
    def height(self) -> float:
        """Rest height in metres: top of the head minus the lowest bone end."""
        rest = np.zeros((len(self.names), 3))
        for k in range(1, len(self.names)):
            rest[k] = rest[self.parents[k]] + self.offsets[k]
        return float(rest[:, 1].max() - rest[:, 1].min())

    # ---- left / right ----------------------------------------------------
    @cached_property
    def twin_index(self) -> np.ndarray:
        """For every bone, the index of its left/right twin (itself if unpaired)."""
        out = np.arange(len(self.names))
        for k, name in enumerate(self.names):
            if len(name) > 1 and name[0] in "lr":
                other = ("r" if name[0] == "l" else "l") + name[1:]
                if other in self.index:
                    out[k] = self.index[other]
        return out

    def twin(self, name: str) -> str:
        return self.names[self.twin_index[self.index[name]]]

    def mirror_asymmetry(self) -> dict[str, float]:
        """Per pair ``‖C_r − S·C_l·S‖`` (max abs entry) and dof mismatch as inf.

        Zero (to rounding) for CMU skeletons, which is what makes the channel-level
        mirror (swap, negate ry and rz) exact.
        """
        out = {}
        for k, t in enumerate(self.twin_index):
            name = self.names[k]
            if t == k or name[0] != "l":
                continue
            if self.dof_of(name) != self.dof_of(self.names[t]):
                out[name] = float("inf")
                continue
            diff = self.axis_matrices[t] - SAGITTAL @ self.axis_matrices[k] @ SAGITTAL
            out[name] = float(np.abs(diff).max())
        for k, t in enumerate(self.twin_index):
            if t == k:
                diff = self.axis_matrices[k] - SAGITTAL @ self.axis_matrices[k] @ SAGITTAL
                out[self.names[k]] = float(np.abs(diff).max())
        return out

    def channel_mirror_exact(self, tol: float = 1e-9) -> bool:
        """True when swapping l/r lines and negating ry, rz mirrors every rotation."""
        return all(v <= tol for v in self.mirror_asymmetry().values())

    def offset_asymmetry(self) -> np.ndarray:
        """Per bone ``‖v_k − S·v_twin(k)‖`` in metres, (B,): how far the rest
        skeleton is from its own mirror image, bone by bone."""
        mirrored = self.offsets[self.twin_index] @ SAGITTAL
        return np.linalg.norm(self.offsets - mirrored, axis=1)

    def chain_asymmetry(self) -> np.ndarray:
        """Per bone the sum of :meth:`offset_asymmetry` along its chain to the root,
        in metres, (B,): a bound on how far forward kinematics of a mirrored motion
        can land from the mirrored positions (rotations keep lengths)."""
        own = self.offset_asymmetry()
        out = np.zeros_like(own)
        for k in range(1, len(self.names)):
            out[k] = out[self.parents[k]] + own[k]
        return out

    # ---- joint sets ------------------------------------------------------
    def joint_set(self, joints: str | tuple | list = "paper") -> tuple[str, ...]:
        """Resolve a joint-set name or a list of bone names to rotating bone names."""
        if isinstance(joints, str):
            if joints == "all":
                return self.rotating
            if joints not in JOINT_SETS:
                raise ParameterError(
                    f"unknown joint set {joints!r}; choose one of {', '.join(JOINT_SET_NAMES)}")
            names = JOINT_SETS[joints]
        else:
            names = tuple(joints)
            if not names:
                raise ParameterError("a joint set needs at least one joint")
        rotating = set(self.rotating)
        missing = [n for n in names if n not in rotating]
        if missing:
            raise ParameterError(
                f"skeleton {self.name!r} has no rotating bone {', '.join(missing)}")
        return tuple(names)

    # ---- derived skeletons ------------------------------------------------
    def symmetrized(self) -> "Skeleton":
        """A left/right-symmetric copy: each right bone becomes the mirror of its
        left twin, each unpaired bone loses its lateral component. On it, forward
        kinematics of the mirrored motion equals the mirrored positions exactly."""
        new = []
        for bone in self.bones:
            d = np.asarray(bone.direction, dtype=float)
            axis = bone.axis
            if bone.name[0] == "r" and self.twin(bone.name) != bone.name:
                left = self._bone_by_name[self.twin(bone.name)]
                d = np.asarray(left.direction) * np.array([-1.0, 1.0, 1.0])
                length = left.length
                axis = (left.axis[0], -left.axis[1], -left.axis[2])
                order, dof = left.axis_order, left.dof
            else:
                length, order, dof = bone.length, bone.axis_order, bone.dof
                if self.twin(bone.name) == bone.name:
                    d = d * np.array([0.0, 1.0, 1.0])
                    d = d / np.linalg.norm(d) if np.linalg.norm(d) > 0 else np.array([0.0, 1.0, 0.0])
                    axis = (axis[0], 0.0, 0.0)
            new.append(Bone(bone.name, bone.id, tuple(float(x) for x in d), length,
                            tuple(float(x) for x in axis), order, dof, bone.limits))
        return Skeleton(name=self.name + "-symmetrized", bones=tuple(new),
                        parent_of=dict(self.parent_of), length_unit=self.length_unit,
                        mass_unit=self.mass_unit, angle_unit=self.angle_unit,
                        version=self.version, root_order=self.root_order,
                        root_axis=self.root_axis, root_position=(0.0, 0.0, 0.0),
                        root_orientation=(0.0, 0.0, 0.0))
