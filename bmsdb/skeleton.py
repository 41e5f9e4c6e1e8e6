"""The source-neutral skeleton: joints, hierarchy, rest offsets, channels, twins, roles.

A :class:`Skeleton` is what any reader (ASF, BVH, a live stream's header) says
about a body, in one form the kinematics, the spectra and the archive use
without knowing the file it came from:

* ``names`` (J,) joints, parents before children, the file's root at index 0;
  ``parents`` (J,) the index of each joint's parent (−1 for the root).
* ``offsets`` (J, 3) metres: the rest vector from the parent's point to the
  joint's point. ``offset_frame`` says in which frame it turns: ``"parent"``
  (BVH: ``p_k = p_parent + W_parent·offset_k``) or ``"own"`` (Acclaim, where a
  bone's own rotation moves its own segment: ``p_k = p_parent + W_k·offset_k``).
  ``end_sites`` (J, 3): the tip of a joint without children (zero where none).
* ``channels`` per joint: the names of its channels in the file's order, in
  bmsdb's spelling ``tx ty tz rx ry rz``; ``rotation_orders`` per joint: the
  axes of its rotation channels in the order of the matrix product, left to
  right (Acclaim ``rx ry rz`` is ``zyx``, i.e. ``Rz·Ry·Rx``; BVH ``Zrotation
  Xrotation Yrotation`` is ``zxy``); ``axes`` (J, 3, 3) each joint's channel
  frame C in the rest frame, so that its rotation is ``C·E·Cᵀ``.
* ``twins`` (J,) each joint's left/right counterpart (itself when unpaired);
  ``roles`` {role: joint name} (``root``, ``left_hip``, ``right_elbow``, ``head``
  …, see :data:`ROLE_JOINT_SETS`); ``reflections`` (J, 3, 3) the constant
  reflection M_j of each joint's frame through the body's sagittal plane
  (``L*_j = M_parentᵀ·L_twin(j)·M_j``); ``up`` the source's up axis, ``unit``
  its length unit (``metres_per_unit`` converts); ``world`` (3, 3) the rotation
  that turns the source's world into the model's (+Y up, +X left, +Z forward),
  applied to the root's rotation and translation (identity for Y-up sources).

It holds no motion and knows no file format: ``source`` is an opaque object
the reader that made it may use to write the skeleton back.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, Mapping

import numpy as np

from .errors import ParameterError
from .rig import JOINT_SETS

ROTATION_CHANNELS = ("rx", "ry", "rz")
TRANSLATION_CHANNELS = ("tx", "ty", "tz")
#: Backwards-compatible names (Acclaim calls channels "dofs").
ROTATION_DOFS, TRANSLATION_DOFS = ROTATION_CHANNELS, TRANSLATION_CHANNELS
#: The world's sagittal reflection: +X is the subject's left, +Y up, +Z forward.
WORLD_SAGITTAL = np.diag([-1.0, 1.0, 1.0])

#: Named joint sets, by role (DESIGN.md §3; the table is :data:`bmsdb.rig.JOINT_SETS`),
#: so they mean the same on every rig. ``paper`` is the paper's 15 joints.
ROLE_JOINT_SETS = JOINT_SETS
#: ``all``: every joint that rotates, resolved per skeleton.
JOINT_SET_NAMES = ("paper", "all", "spine", "legs", "arms")


def _array(value, shape, dtype=float) -> np.ndarray:
    out = np.array(value, dtype=dtype)
    out.setflags(write=False)
    if out.shape != shape:
        raise ParameterError(f"skeleton array has shape {out.shape}, expected {shape}")
    return out


@dataclass(frozen=True, eq=False)
class Skeleton:
    """A source-neutral skeleton (see the module docstring for every field)."""

    name: str
    names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    rotation_orders: tuple[str, ...]
    axes: np.ndarray | None = None
    end_sites: np.ndarray | None = None
    offset_frame: str = "parent"
    twins: np.ndarray | None = None
    roles: Mapping[str, str] = field(default_factory=dict)
    reflections: np.ndarray | None = None
    root_frame: np.ndarray | None = None
    metres_per_unit: float = 1.0
    unit: str = "m"
    up: str = "y"
    world: np.ndarray | None = None
    rig: str = ""
    source_format: str = ""
    source: Any = field(default=None, repr=False)

    def __post_init__(self):
        n = len(self.names)
        put = object.__setattr__
        put(self, "names", tuple(self.names))
        put(self, "parents", _array(self.parents, (n,), np.intp))
        put(self, "offsets", _array(self.offsets, (n, 3)))
        put(self, "axes", _array(np.broadcast_to(np.eye(3), (n, 3, 3)) if self.axes is None
                                 else self.axes, (n, 3, 3)))
        put(self, "end_sites", _array(np.zeros((n, 3)) if self.end_sites is None
                                      else self.end_sites, (n, 3)))
        put(self, "twins", _array(np.arange(n) if self.twins is None else self.twins, (n,),
                                  np.intp))
        put(self, "reflections", _array(np.broadcast_to(WORLD_SAGITTAL, (n, 3, 3))
                                        if self.reflections is None else self.reflections,
                                        (n, 3, 3)))
        put(self, "root_frame", _array(np.eye(3) if self.root_frame is None
                                       else self.root_frame, (3, 3)))
        put(self, "world", _array(np.eye(3) if self.world is None else self.world, (3, 3)))
        put(self, "roles", dict(self.roles))
        if len(self.channels) != n or len(self.rotation_orders) != n:
            raise ParameterError("a skeleton needs channels and a rotation order per joint")
        if self.offset_frame not in ("parent", "own"):
            raise ParameterError(f"offset_frame is 'parent' or 'own', not {self.offset_frame!r}")
        if n == 0 or self.parents[0] != -1 or any(
                not 0 <= p < k for k, p in enumerate(self.parents[1:], start=1)):
            raise ParameterError("joints must list parents before children, the root first")
        if not np.array_equal(self.twins[self.twins], np.arange(n)):
            raise ParameterError("left/right twins must pair joints both ways")
        unknown = sorted(set(self.roles.values()) - set(self.names))
        if unknown:
            raise ParameterError(f"roles name joints the skeleton lacks: {', '.join(unknown)}")

    def __repr__(self) -> str:
        return f"Skeleton({self.name!r}, joints={len(self.names)}, source={self.source_format!r})"

    # ---- structure -------------------------------------------------------
    @cached_property
    def index(self) -> dict[str, int]:
        return {name: k for k, name in enumerate(self.names)}

    def joint(self, name: str) -> int:
        try:
            return self.index[name]
        except KeyError:
            raise ParameterError(f"skeleton {self.name!r} has no joint {name!r}") from None

    def dof_of(self, name: str) -> tuple[str, ...]:
        """The channels of a joint, in the file's order."""
        return self.channels[self.joint(name)]

    @cached_property
    def rotating(self) -> tuple[str, ...]:
        """Joints with at least one rotation channel, root first."""
        return tuple(n for n, ch in zip(self.names, self.channels)
                     if any(c in ROTATION_CHANNELS for c in ch))

    @cached_property
    def children(self) -> tuple[tuple[int, ...], ...]:
        out: list[list[int]] = [[] for _ in self.names]
        for k, p in enumerate(self.parents[1:], start=1):
            out[p].append(k)
        return tuple(tuple(c) for c in out)

    # ---- geometry (metres, rest frame) -----------------------------------
    @property
    def axis_matrices(self) -> np.ndarray:
        """Each joint's channel frame C (J, 3, 3) (Acclaim's ``axis``)."""
        return self.axes

    @cached_property
    def rest_positions(self) -> np.ndarray:
        """Joint points of the rest pose (every rotation the identity), (J, 3)."""
        rest = np.zeros((len(self.names), 3))
        for k in range(1, len(self.names)):
            rest[k] = rest[self.parents[k]] + self.offsets[k]
        return rest

    @cached_property
    def height(self) -> float:
        """Stature in metres: the rest pose's extent along Y when it stands upright
        (Acclaim, most BVH rigs), else the length along the bones from the head's
        tip through the root to the farthest foot joint (a rig whose zero pose lies
        down or bends, as Bandai-Namco's does). A foot's End Site runs forward
        along the toes, not down, so it adds length but no height."""
        rest = self.rest_positions
        tips = rest + np.where(np.any(self.end_sites != 0, axis=1)[:, None], self.end_sites, 0)
        ys = np.concatenate([rest[:, 1], tips[:, 1]])
        upright = float(ys.max() - ys.min())
        along = self._stature_along_bones()
        return upright if along is None or upright >= 0.8 * along else along

    def _stature_along_bones(self) -> float | None:
        head = self.roles.get("head")
        feet = [self.roles[r] for r in ("left_toes", "left_ankle", "right_toes", "right_ankle")
                if r in self.roles]
        if head is None or not feet:
            return None
        def to_root(k: int) -> float:
            total = 0.0
            while k > 0:
                total += float(np.linalg.norm(self.offsets[k]))
                k = self.parents[k]
            return total
        def tip(k: int) -> float:
            return float(np.linalg.norm(self.end_sites[k])) if self.offset_frame == "parent" else 0.0
        root = self.index.get(self.roles.get("root", self.names[0]), 0)
        base = to_root(root)
        h = self.index[head]
        foot = max(to_root(self.index[f]) for f in feet)
        return (to_root(h) - base + tip(h)) + (foot - base)

    # ---- left / right ----------------------------------------------------
    @property
    def twin_index(self) -> np.ndarray:
        return self.twins

    def twin(self, name: str) -> str:
        return self.names[self.twins[self.joint(name)]]

    def _parent_reflection(self, k: int) -> np.ndarray:
        p = self.parents[k]
        return WORLD_SAGITTAL if p < 0 else self.reflections[p]

    def offset_asymmetry(self) -> np.ndarray:
        """Per joint how far the rest skeleton is from its own mirror image, in
        metres (J,): ``‖M·offset_k − offset_twin(k)‖`` with M the reflection of
        the frame the offset turns in."""
        out = np.zeros(len(self.names))
        for k, t in enumerate(self.twins):
            m = self.reflections[k] if self.offset_frame == "own" else self._parent_reflection(k)
            out[k] = np.linalg.norm(m @ self.offsets[k] - self.offsets[t])
        return out

    def chain_asymmetry(self) -> np.ndarray:
        """Per joint the sum of :meth:`offset_asymmetry` along its chain to the root,
        in metres, (J,): a bound on how far forward kinematics of a mirrored motion
        can land from the mirrored positions (rotations keep lengths)."""
        own = self.offset_asymmetry()
        out = np.zeros_like(own)
        for k in range(1, len(self.names)):
            out[k] = out[self.parents[k]] + own[k]
        return out

    def mirror_asymmetry(self) -> dict[str, float]:
        """Per joint how far the channel-level mirror (swap twins' channels, negate
        ``ry`` and ``rz``) is from the rotation mirror: ``‖C_twin − S·C·S‖`` (max
        abs entry), inf where twins' channels differ or a reflection is not S.
        Zero (to rounding) for CMU skeletons."""
        out = {}
        for k, t in enumerate(self.twins):
            name = self.names[k]
            if k > t:
                continue
            if (self.channels[k] != self.channels[t]
                    or self.rotation_orders[k] != self.rotation_orders[t]
                    or not np.allclose(self.reflections[k], WORLD_SAGITTAL)
                    or not np.allclose(self.reflections[t], WORLD_SAGITTAL)):
                out[name] = float("inf")
                continue
            diff = self.axes[t] - WORLD_SAGITTAL @ self.axes[k] @ WORLD_SAGITTAL
            out[name] = float(np.abs(diff).max())
        return out

    def channel_mirror_exact(self, tol: float = 1e-9) -> bool:
        """True when swapping twins' channels and negating ry, rz (and the root's
        tx) mirrors every rotation exactly."""
        return all(v <= tol for v in self.mirror_asymmetry().values())

    # ---- joint sets ------------------------------------------------------
    def joint_set(self, joints: str | tuple | list = "paper") -> tuple[str, ...]:
        """Resolve a joint-set name (by role) or a list of joint names to rotating joints."""
        if isinstance(joints, str):
            if joints == "all":
                return self.rotating
            if joints not in ROLE_JOINT_SETS:
                raise ParameterError(
                    f"unknown joint set {joints!r}; choose one of {', '.join(JOINT_SET_NAMES)}")
            names = tuple(self.roles[r] for r in ROLE_JOINT_SETS[joints] if r in self.roles)
            if not names:
                raise ParameterError(f"skeleton {self.name!r} has no joint with a role of "
                                     f"the set {joints!r}; name the roles in a rig file")
        else:
            names = tuple(joints)
            if not names:
                raise ParameterError("a joint set needs at least one joint")
        rotating = set(self.rotating) | {self.roles.get("root")}
        missing = [n for n in names if n not in rotating]
        if missing:
            raise ParameterError(
                f"skeleton {self.name!r} has no rotating joint {', '.join(missing)}")
        return tuple(names)

    # ---- derived skeletons ------------------------------------------------
    def replace(self, **changes) -> "Skeleton":
        fields = {f: getattr(self, f) for f in self.__dataclass_fields__}
        fields.update(changes)
        return Skeleton(**fields)

    def symmetrized(self) -> "Skeleton":
        """A left/right-symmetric copy: each twin of an earlier joint becomes its
        mirror (offset, end site; with the reflection S also its channel frame and
        channels), each unpaired joint loses what breaks its own symmetry. On it,
        forward kinematics of the mirrored motion equals the mirrored positions
        exactly, on any rig (the mirror condition ``M·offset = offset_twin``)."""
        s = WORLD_SAGITTAL
        plain_s = np.allclose(self.reflections, s)
        offsets, ends = self.offsets.copy(), self.end_sites.copy()
        axes, channels, orders = self.axes.copy(), list(self.channels), list(self.rotation_orders)
        own = self.offset_frame == "own"
        for k, t in enumerate(self.twins):
            m = self.reflections[k] if own else self._parent_reflection(k)
            if t == k:
                sym = (offsets[k] + m @ offsets[k]) / 2
                if k > 0 and np.linalg.norm(sym) > 0:
                    sym *= np.linalg.norm(offsets[k]) / np.linalg.norm(sym)
                offsets[k] = sym
                ends[k] = (ends[k] + self.reflections[k] @ ends[k]) / 2
                if plain_s:
                    axes[k] = _symmetric_frame(axes[k])
            elif k > t:  # the later of the two becomes the mirror of the earlier
                m_t = self.reflections[t] if own else self._parent_reflection(t)
                offsets[k], ends[k] = m_t @ offsets[t], self.reflections[t] @ ends[t]
                if plain_s:
                    axes[k] = s @ axes[t] @ s
                    channels[k], orders[k] = channels[t], orders[t]
        return self.replace(name=self.name + "-symmetrized", offsets=offsets, end_sites=ends,
                            axes=axes, channels=tuple(channels), rotation_orders=tuple(orders),
                            source=None)


def _symmetric_frame(c: np.ndarray) -> np.ndarray:
    """The nearest rotation that commutes with S: a turn about the lateral axis."""
    angle = np.arctan2(c[2, 1] - c[1, 2], c[1, 1] + c[2, 2])
    out = np.eye(3)
    out[1, 1] = out[2, 2] = np.cos(angle)
    out[2, 1], out[1, 2] = np.sin(angle), -np.sin(angle)
    return out
