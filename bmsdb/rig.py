"""Rigs: left/right twins, body roles and the per-joint mirror of any skeleton.

Pure functions on plain arrays and names, for the source-neutral skeleton:
``names`` (J,), ``parents`` (J,) int (−1 for the root, parents before children),
``offsets`` (J, 3) metres (the vector from the parent joint to this one in the
parent's rest frame), ``end_sites`` (J, 3) metres (zero where a joint has none).
Local rotations L_j give W_j = W_parent·L_j and p_j = p_parent + W_parent·offset_j.
The world is Y-up, +X the subject's left, +Z forward.

**The mirror** (../shared/mocap/bvh/README.md): each joint has a constant
reflection M_j (orthogonal, det −1, M_twin(j) = M_jᵀ) and the mirrored motion is
``L*_j = M_parentᵀ·L_twin(j)·M_j``, the root ``S_w·R·M_root`` with S_w =
diag(−1, 1, 1); its forward kinematics is the mirrored positions exactly where
``M_parent·offset_c = offset_twin(c)`` for every child c. For a joint that is its
own twin M_j is the sagittal plane seen from the joint, ``G_jᵀ·S·G_j`` in any
symmetric pose, so a reflection: symmetric with one eigenvalue −1 (−I is not one).

**Roles** (``left_hip``, ``chest``…) name the joints a body part means on any rig,
so joint sets (``paper``, ``legs``…) select the same body on every rig. Limbs are
found from common names, the spine chain from the structure.

**Rig files** (TOML) name twins, roles and reflections where names say nothing::

    name = "my rig"
    optional = ["RL_Root"]     # joints that may be absent (built-in rigs, variants)
    [roles]
    left_hip = "Jnt12"
    [twins]
    "Jnt12" = "Jnt20"          # a joint paired with itself is unpaired
    [mirror]
    "Jnt12" = [[-1, 0, 0], [0, 1, 0], [0, 0, 1]]   # rows; orthogonal, det −1
    "Jnt3" = "-z"              # shorthands: "-x", "-y", "-z" (one axis negated),
    "Jnt4" = "-I"              # "-I" (all three), or the images of x, y, z: "y x z"

A reflection named for one twin gives the other's as its transpose. The two known
rigs (Bandai-Namco, iClone Character Creator) have built-in files in
``bmsdb/rigs/``, recognised by their joint names.
"""
from __future__ import annotations

import functools
import itertools
import re
import tomllib
from dataclasses import dataclass, field
from importlib import resources

import numpy as np

from .errors import ParameterError, ParseError, SkeletonError
from .rotations import SAGITTAL, heading_angle, matrix_to_quaternion

# ---- roles -------------------------------------------------------------------------


@dataclass(frozen=True)
class Role:
    """One body role: ``name`` as used in rig files and joint sets, ``side`` "left",
    "right" or None, ``twin`` the role on the other side (itself if central),
    ``part`` "spine", "head", "legs" or "arms", ``help`` what joint it is."""

    name: str
    side: str | None
    twin: str
    part: str
    help: str


_CENTRAL = (
    ("root", "spine", "the joint carrying the pelvis (CMU root, Bandai Hips, iClone CC_Base_Hip)"),
    ("spine", "spine", "lowest spine joint above the root (CMU lowerback)"),
    ("spine_upper", "spine", "middle spine joint (CMU upperback)"),
    ("chest", "spine", "spine joint the arms branch from (CMU thorax)"),
    ("neck", "head", "lower neck joint (CMU lowerneck)"),
    ("neck_upper", "head", "upper neck joint (CMU upperneck)"),
    ("head", "head", "the head"),
)
_SIDED = (
    ("clavicle", "arms", "clavicle / collar (CMU lclavicle)"),
    ("shoulder", "arms", "the joint whose rotation moves the upper arm (CMU lhumerus)"),
    ("elbow", "arms", "the joint whose rotation moves the forearm (CMU lradius)"),
    ("wrist", "arms", "the joint whose rotation moves the hand (CMU lwrist)"),
    ("hand", "arms", "the hand below a separate wrist joint (CMU lhand)"),
    ("fingers", "arms", "the fingers, or the index finger's base (CMU lfingers)"),
    ("thumb", "arms", "the thumb's base (CMU lthumb)"),
    ("hip", "legs", "the joint whose rotation moves the thigh (CMU lfemur)"),
    ("knee", "legs", "the joint whose rotation moves the shin (CMU ltibia)"),
    ("ankle", "legs", "the joint whose rotation moves the foot (CMU lfoot)"),
    ("toes", "legs", "the toes (CMU ltoes)"),
)
_OTHER_SIDE = {"left": "right", "right": "left"}

#: Every role, central ones first.
ROLES: tuple[Role, ...] = tuple(
    [Role(n, None, n, part, h) for n, part, h in _CENTRAL]
    + [Role(f"{side}_{n}", side, f"{_OTHER_SIDE[side]}_{n}", part, f"{side} {h}")
       for side in ("left", "right") for n, part, h in _SIDED])
ROLE_BY_NAME: dict[str, Role] = {r.name: r for r in ROLES}


def _both(*parts: str) -> tuple[str, ...]:
    return tuple(f"{side}_{p}" for side in ("left", "right") for p in parts)


#: Joint sets by role, in the order states are built (CMU: bmsdb.skeleton.JOINT_SETS).
#: ``paper`` is the paper's 15 joints. A role a rig lacks is left out.
JOINT_SETS: dict[str, tuple[str, ...]] = {
    "paper": ("root", "spine", "spine_upper", "chest", "neck", "neck_upper", "head",
              "left_hip", "right_hip", "left_knee", "right_knee",
              "left_shoulder", "right_shoulder", "left_elbow", "right_elbow"),
    "spine": ("spine", "spine_upper", "chest", "neck", "neck_upper", "head"),
    "legs": _both("hip", "knee", "ankle", "toes"),
    "arms": _both("clavicle", "shoulder", "elbow", "wrist", "hand", "fingers", "thumb"),
}


def role_joints(roles: dict[str, str], joint_set: str) -> tuple[str, ...]:
    """The joint names of a joint set on a rig, in the set's order, roles the rig
    lacks left out. ``roles`` maps role -> joint name."""
    if joint_set not in JOINT_SETS:
        raise ParameterError(f"unknown joint set {joint_set!r}; choose one of "
                             f"{', '.join(JOINT_SETS)}")
    return tuple(roles[r] for r in JOINT_SETS[joint_set] if r in roles)


# ---- twins from names -----------------------------------------------------------------

def _swap_word(m: re.Match) -> str:
    word = m.group(0)
    other = "right" if word.lower() == "left" else "left"
    if word.isupper():
        return other.upper()
    return other.capitalize() if word[0].isupper() else other


def _swap_letter(m: re.Match) -> str:
    return {"L": "R", "R": "L", "l": "r", "r": "l"}[m.group(0)]


# Side markers, most specific first. Each is an involution on names; a name pairs
# only with a counterpart that exists, so ``root`` or ``lowerback`` stay alone.
_SIDE_RULES = (
    (re.compile(r"left|right", re.IGNORECASE), _swap_word),      # LeftArm, thigh_left, LEFT_
    (re.compile(r"(?<![A-Za-z0-9])[LRlr](?![A-Za-z0-9])"), _swap_letter),  # L_Thigh, thigh.L, foot_l
    (re.compile(r"^[lr](?=[a-z])"), _swap_letter),                 # CMU lfemur
    (re.compile(r"^[LR](?=[A-Z])"), _swap_letter),                 # LHipJoint, LThumb
    (re.compile(r"(?<=[a-z])[LR]$"), _swap_letter),                # ArmL
)


def _side_marker(name: str, twin: str) -> tuple[str, str] | None:
    """(side, name without its marker) when ``twin`` is ``name`` with one rule's
    markers swapped, else None."""
    for pattern, swap in _SIDE_RULES:
        if pattern.search(name) and pattern.sub(swap, name) == twin:
            m = pattern.search(name)
            side = "left" if m.group(0).lower() in ("left", "l") else "right"
            return side, pattern.sub("", name)
    return None


def find_twins(names) -> np.ndarray:
    """Left/right twins from the names in use: ``Left…``/``Right…`` anywhere (any
    case), delimited ``L``/``R`` tokens (``L_…``, ``…_R``, ``.L``, ``CC_Base_L_…``),
    CMU's ``l…``/``r…`` and ``L…``/``R…`` before a capital, ``…L``/``…R`` after a
    lower-case letter. A name pairs only with a counterpart that exists, each at
    most once; unpaired joints twin themselves. (J,) names -> (J,) int."""
    names = list(names)
    index = {n: k for k, n in enumerate(names)}
    twins = np.arange(len(names))
    paired = np.zeros(len(names), bool)
    for pattern, swap in _SIDE_RULES:
        for k, name in enumerate(names):
            if paired[k] or not pattern.search(name):
                continue
            other = index.get(pattern.sub(swap, name))
            if other is not None and other != k and not paired[other]:
                twins[k], twins[other] = other, k
                paired[k] = paired[other] = True
    return twins


# ---- roles from names and structure ---------------------------------------------------

# Name cores (lower case, no separators, no trailing digits, side marker removed).
_LIMB_CORES = {
    "hip": ("hip", "thigh", "upleg", "upperleg", "femur"),
    "knee": ("knee", "calf", "leg", "lowerleg", "shin", "tibia"),
    "ankle": ("ankle",),
    "toes": ("toe", "toes", "toebase", "ball"),
    "clavicle": ("clavicle", "collar", "collarbone"),
    "shoulder": ("upperarm", "arm", "humerus"),
    "elbow": ("elbow", "forearm", "lowerarm", "radius"),
    "wrist": ("wrist",),
    "fingers": ("fingers", "finger", "fingerbase", "index", "handindex"),
    "thumb": ("thumb", "handthumb"),
}
_CORE_ROLE = {core: role for role, cores in _LIMB_CORES.items() for core in cores}
_PREFIXES = re.compile(r"^(cc_base_|bip0*1[ _]?|joint_)", re.IGNORECASE)


def _core(name: str) -> str:
    name = name.rsplit(":", 1)[-1]          # mixamorig:LeftArm
    name = _PREFIXES.sub("", name)
    core = re.sub(r"[^a-z0-9]", "", name.lower())
    return re.sub(r"[0-9]+$", "", core)


def _sides_and_cores(names, twins) -> list[tuple[str | None, str]]:
    out = []
    for k, name in enumerate(names):
        marker = None if twins[k] == k else _side_marker(name, names[twins[k]])
        if marker is None:
            out.append((None, _core(name)))
        else:
            out.append((marker[0], _core(marker[1])))
    return out


def _children(parents) -> list[list[int]]:
    kids: list[list[int]] = [[] for _ in parents]
    for k, p in enumerate(parents):
        if p >= 0:
            kids[p].append(k)
    return kids


def _ancestors(parents, k: int) -> list[int]:
    """k, its parent, ... up to the root."""
    out = []
    while k >= 0:
        out.append(k)
        k = int(parents[k])
    return out


def _is_ancestor(parents, a: int, b: int) -> bool:
    return a in _ancestors(parents, b)


def _common_ancestor(parents, joints) -> int | None:
    joints = list(joints)
    if not joints:
        return None
    common = set(_ancestors(parents, joints[0]))
    for j in joints[1:]:
        common &= set(_ancestors(parents, j))
    return next(a for a in _ancestors(parents, joints[0]) if a in common) if common else None


def _one_per_role(found: dict[str, list[int]], names, parents) -> dict[str, int]:
    """A role matched by a chain (Thumb1 → Thumb2 …) is its top joint; by joints on
    separate branches, an error naming two of them."""
    out = {}
    for role, joints in found.items():
        top = min(joints, key=lambda j: len(_ancestors(parents, j)))
        stray = [j for j in joints if not _is_ancestor(parents, top, j)]
        if stray:
            raise SkeletonError(f"role {role} matches two joints, {names[top]} and "
                                f"{names[stray[0]]}; name it in a rig file")
        out[role] = top
    return out


def _limb_roles(names, parents, twins) -> dict[str, int]:
    sides = _sides_and_cores(names, twins)
    kids = _children(parents)

    def below(k, cores, side):
        stack = list(kids[k])
        while stack:
            j = stack.pop()
            if sides[j][0] == side and sides[j][1] in cores:
                return True
            stack.extend(kids[j])
        return False

    has = {(side, core) for side, core in sides}
    found: dict[str, list[int]] = {}
    for k, (side, core) in enumerate(sides):
        if side is None:
            continue
        role = _CORE_ROLE.get(core)
        if core == "shoulder":   # Mixamo/Bandai shoulder = clavicle above an upper arm
            role = "clavicle" if below(k, _LIMB_CORES["shoulder"], side) else "shoulder"
        elif core == "hand":     # the wrist joint, unless a separate wrist exists (CMU)
            role = "hand" if (side, "wrist") in has else "wrist"
        elif core == "foot":     # the ankle joint, unless a separate ankle exists (SMPL)
            role = "toes" if (side, "ankle") in has else "ankle"
        if role is not None:
            found.setdefault(f"{side}_{role}", []).append(k)
    return _one_per_role(found, names, parents)


def _subtree_length(parents, offsets) -> np.ndarray:
    length = np.linalg.norm(np.asarray(offsets, float), axis=1)
    out = length.copy()
    for k in range(len(parents) - 1, 0, -1):
        if parents[k] >= 0:
            out[parents[k]] += out[k]
    return out - length


def _walk_to_head(start, parents, offsets, twins, avoid) -> int:
    """No joint is named head: follow the unpaired child with the longest subtree
    (not the legs' branch) from ``start`` to a leaf."""
    kids = _children(parents)
    reach = _subtree_length(parents, offsets)
    k = start
    while True:
        options = [c for c in kids[k] if twins[c] == c
                   and not any(_is_ancestor(parents, c, a) for a in avoid)]
        if not options:
            return k
        k = max(options, key=lambda c: reach[c])


def _spine_roles(names, parents, offsets, twins, known: dict[str, int]) -> dict[str, int]:
    """root, spine… head from the structure: the root carries both legs and the
    spine; the chest is where the arms branch; the chain between is split evenly."""
    hips = [known[r] for r in ("left_hip", "right_hip") if r in known]
    arms = [known[r] for r in ("left_clavicle", "right_clavicle") if r in known] or \
           [known[r] for r in ("left_shoulder", "right_shoulder") if r in known]
    chest = known.get("chest", _common_ancestor(parents, arms) if len(arms) == 2 else None)
    head = known.get("head")
    if head is None:
        heads = [k for k, n in enumerate(names) if twins[k] == k and _core(n) == "head"]
        head = _one_per_role({"head": heads}, names, parents)["head"] if heads else None
    root = known.get("root")
    if head is None:
        start = chest if chest is not None else (root if root is not None else
                                                 _common_ancestor(parents, hips))
        if start is None:
            return {}
        head = _walk_to_head(start, parents, offsets, twins, hips)
    if root is None:
        root = _common_ancestor(parents, hips + [head]) if hips else None
    if root is None or root == head:
        return {} if root is None else {"root": root}
    path = _ancestors(parents, head)
    if root not in path:
        raise SkeletonError(f"the head {names[head]} is not above the root {names[root]}")
    chain = list(reversed(path[:path.index(root)]))[:-1]    # root (excl.) .. head (excl.)
    if chest not in chain:
        necks = [i for i, k in enumerate(chain) if "neck" in _core(names[k])]
        chest = chain[necks[0] - 1] if necks and necks[0] > 0 else (chain[-1] if chain else None)
    out = {"root": root, "head": head}
    if chest is None:
        return out
    torso, neck = chain[:chain.index(chest) + 1], chain[chain.index(chest) + 1:]
    out["chest"] = chest
    if len(torso) >= 2:
        out["spine"] = torso[0]
    if len(torso) >= 3:
        out["spine_upper"] = torso[len(torso) // 2]
    if neck:
        out["neck"] = neck[0]
    if len(neck) >= 2:
        out["neck_upper"] = neck[-1]
    return out


def _find_roles(names, parents, offsets, twins, fixed):
    names = list(names)
    parents = np.asarray(parents)
    index = {n: k for k, n in enumerate(names)}
    roles = {r: index[j] for r, j in (fixed or {}).items()}
    source = {r: "rig file" for r in roles}
    for found, how in ((_limb_roles(names, parents, twins), "names"),
                       (None, "structure")):
        if found is None:
            found = _spine_roles(names, parents, offsets, twins, roles)
        taken = set(roles.values())
        for r, k in found.items():
            if r not in roles and k not in taken:
                roles[r], source[r] = k, how
    order = [r.name for r in ROLES if r.name in roles]
    return {r: names[roles[r]] for r in order}, {r: source[r] for r in order}


def find_roles(names, parents, offsets, twins, *, fixed: dict[str, str] | None = None,
               ) -> dict[str, str]:
    """Roles from common names (limbs) and the structure (root and spine chain).

    ``fixed`` (role -> joint name, e.g. from a rig file) is taken as given and the
    rest found around it. A role not found is absent; a role matched by joints on
    two branches raises :class:`SkeletonError` naming both. (J,), (J,), (J, 3),
    (J,) -> {role: joint name}, in the order of :data:`ROLES`."""
    return _find_roles(names, parents, offsets, twins, fixed)[0]


# ---- reflections ------------------------------------------------------------------------

def _signed_permutations() -> np.ndarray:
    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            m = np.zeros((3, 3))
            m[list(perm), [0, 1, 2]] = signs
            out.append(m)
    return np.array(out)


def _preference(m: np.ndarray) -> tuple:
    # Ties go first to S_w (rigs whose zero pose is its own mirror: CMU, iClone),
    # then −I (Maya's "behaviour" mirror), then diagonal ones.
    named = [SAGITTAL, -np.eye(3), np.diag([1.0, -1.0, 1.0]), np.diag([1.0, 1.0, -1.0])]
    for rank, n in enumerate(named):
        if np.array_equal(m, n):
            return (rank,)
    return (len(named), tuple(m.ravel()))


_PERMS = _signed_permutations()
_FLIPS = np.array(sorted((m for m in _PERMS if np.linalg.det(m) < 0), key=_preference))
#: Signed permutations that are reflections (symmetric, trace 1): for self-twins.
_PLANES = np.array([m for m in _FLIPS if np.array_equal(m, m.T) and np.trace(m) == 1])


def _constraints(k, kids, twins, offsets, end_sites):
    pairs = [(offsets[c], offsets[twins[c]]) for c in kids[k]]
    pairs.append((end_sites[k], end_sites[twins[k]]))
    return pairs


def reflection_candidates(parents, offsets, end_sites, twins, *, tolerance: float = 0.5):
    """Per joint the signed permutations M (det −1, M_twin = M_jᵀ, reflections for
    self-twins) that map every child offset a (and the end site) onto its twin's b:
    misfit ``max ‖M·a − b‖ / max(‖a‖, ‖b‖) <= tolerance``; vectors shorter than 1e-3
    of the longest offset say nothing. 0.5 (about 30°) because CMU's own left/right
    asymmetry reaches 0.33 on short bones while a wrong axis is off by 1.4 or more;
    so a near-axis bone fits several (Bandai's spine: both lateral axes), and the
    tie is left to motion or to the preference order (S_w, −I, diagonal …) the
    candidates come in. Where none fits, the least-off one alone, ``fits`` False.

    (J,), (J, 3), (J, 3), (J,) -> (list of J arrays (K_j, 3, 3), fits (J,) bool)."""
    parents = np.asarray(parents)
    offsets = np.asarray(offsets, float)
    end_sites = np.asarray(end_sites, float)
    twins = np.asarray(twins)
    kids = _children(parents)
    scale = max(np.abs(offsets).max(), np.abs(end_sites).max(), 1e-300)
    out: list = [None] * len(parents)
    fits = np.ones(len(parents), bool)
    for k in range(len(parents)):
        t = int(twins[k])
        if t < k:
            out[k] = np.transpose(out[t], (0, 2, 1))
            fits[k] = fits[t]
            continue
        pool = _PLANES if t == k else _FLIPS
        misfit = np.zeros(len(pool))
        for a, b in _constraints(k, kids, twins, offsets, end_sites):
            size = max(np.linalg.norm(a), np.linalg.norm(b))
            if size >= 1e-3 * scale:
                misfit = np.maximum(misfit, np.linalg.norm(pool @ a - b, axis=1) / size)
        ok = misfit <= tolerance
        fits[k] = ok.any()
        out[k] = pool[ok] if fits[k] else pool[[int(np.argmin(misfit))]]
    return out, fits


def reflections_from_rest(parents, offsets, end_sites, twins, *, tolerance: float = 0.5):
    """Each joint's reflection from the rest pose: the preferred candidate of
    :func:`reflection_candidates`. ``ambiguous`` marks joints the rest pose does not
    settle: several fit (a limb along one axis: twist about the bone is free) or
    none does. (J,), (J, 3), (J, 3), (J,) -> ((J, 3, 3), (J,) bool)."""
    candidates, fits = reflection_candidates(parents, offsets, end_sites, twins,
                                             tolerance=tolerance)
    m = np.array([c[0] for c in candidates])
    ambiguous = np.array([len(c) > 1 for c in candidates]) | ~fits
    return m, ambiguous


def _heading_matrices(headings) -> np.ndarray:
    h = np.asarray(headings, float)
    c, s = np.cos(h), np.sin(h)
    out = np.zeros(h.shape + (3, 3))
    out[..., 0, 0] = c
    out[..., 0, 2] = s
    out[..., 1, 1] = 1.0
    out[..., 2, 0] = -s
    out[..., 2, 2] = c
    return out


def motion_reflection_means(global_rotations, twins, headings=None, *,
                            world_joints=None) -> np.ndarray:
    """The mean over frames of G_twinᵀ·S_f·G_j, symmetrised so that joint and twin
    agree (E_twin = E_jᵀ). S_f is the sagittal reflection of frame f's heading
    (radians about +Y, ``headings`` (N,)); None takes S_w (subject facing ±Z).
    ``world_joints`` (J,) bool marks joints above the body (a BVH root above the
    pelvis): they do not turn with the subject, so S_w is theirs whatever the heading.
    (N, J, 3, 3), (J,), (N,) -> (J, 3, 3)."""
    g = np.asarray(global_rotations, float)
    twins = np.asarray(twins)
    world = np.broadcast_to(SAGITTAL, (g.shape[0], 3, 3))
    s = np.broadcast_to(world, (g.shape[1],) + world.shape)
    if headings is not None:
        h = _heading_matrices(headings)
        s = np.repeat((h @ SAGITTAL @ np.transpose(h, (0, 2, 1)))[None], g.shape[1], axis=0)
        if world_joints is not None:
            s[np.asarray(world_joints, bool)] = world
    e = np.einsum("njba,jnbc,njcd->jad", g[:, twins], s, g) / g.shape[0]
    return 0.5 * (e + np.transpose(e[twins], (0, 2, 1)))


def _closest(pool: np.ndarray, target: np.ndarray) -> np.ndarray:
    return pool[int(np.argmax(np.einsum("kab,ab->k", pool, target)))]


def reflections_from_motion(global_rotations, twins, headings=None, *,
                            world_joints=None) -> np.ndarray:
    """Reflections estimated from motion: :func:`motion_reflection_means` snapped to
    the nearest signed permutation with det −1 (a reflection for self-twins). Per
    clip this is unreliable on limbs (README: a 90° twist in 40 of 186 Bandai
    files); use it to break ties among the rest-pose candidates.
    (N, J, 3, 3), (J,), (N,) -> (J, 3, 3)."""
    twins = np.asarray(twins)
    means = motion_reflection_means(global_rotations, twins, headings,
                                    world_joints=world_joints)
    out = np.empty_like(means)
    for k, t in enumerate(twins):
        if t < k:
            out[k] = out[t].T
        else:
            out[k] = _closest(_PLANES if t == k else _FLIPS, means[k])
    return out


def _snap_axis(v: np.ndarray, degrees: float) -> np.ndarray:
    v = v / np.linalg.norm(v)
    axis = np.argmax(np.abs(v))
    if abs(v[axis]) >= np.cos(np.radians(degrees)):
        out = np.zeros(3)
        out[axis] = np.sign(v[axis])
        return out
    return v


def root_frame(root_reflection, lateral, up, *, snap_degrees: float = 20.0) -> np.ndarray:
    """The root's canonical frame A (columns: the subject's left, up, forward in the
    root joint's own coordinates): left = the −1 eigenvector of M_root signed toward
    ``lateral`` (e.g. left hip minus right hip at rest), up = ``up`` (e.g. toward the
    spine) snapped to the nearest axis within ``snap_degrees`` and made orthogonal
    to left, forward = left × up. Then W_root·A is the identity for a subject
    standing upright facing +Z, and M_root = A·S_w·Aᵀ.
    (3, 3), (3,), (3,) -> (3, 3)."""
    m = np.asarray(root_reflection, float)
    values, vectors = np.linalg.eigh(0.5 * (m + m.T))
    left = vectors[:, int(np.argmin(values))]
    lateral = np.asarray(lateral, float)
    if abs(left @ lateral) < 1e-9 * max(np.linalg.norm(lateral), 1e-300):
        raise SkeletonError("the root's mirror axis is perpendicular to its left side")
    left = left * np.sign(left @ lateral)
    up = _snap_axis(np.asarray(up, float), snap_degrees)
    up = up - (up @ left) * left
    if np.linalg.norm(up) < 1e-6:
        raise SkeletonError("the spine runs along the root's mirror axis")
    up /= np.linalg.norm(up)
    return np.column_stack([left, up, np.cross(left, up)])


def rest_positions(parents, offsets) -> np.ndarray:
    """Joint positions in the zero pose (every rotation the identity), in the
    root's frame. (J,), (J, 3) -> (J, 3)."""
    offsets = np.asarray(offsets, float)
    out = np.zeros_like(offsets)
    for k, p in enumerate(parents):
        out[k] = offsets[k] + (out[p] if p >= 0 else 0.0)
    return out


def offset_asymmetry(parents, offsets, twins, reflections) -> np.ndarray:
    """Per joint ‖M_parent·offset_j − offset_twin(j)‖ (root 0), (J,): how far the
    rest skeleton is from its own mirror under these reflections."""
    parents = np.asarray(parents)
    offsets = np.asarray(offsets, float)
    out = np.zeros(len(parents))
    for k, p in enumerate(parents):
        if p >= 0:
            out[k] = np.linalg.norm(reflections[p] @ offsets[k] - offsets[twins[k]])
    return out


def chain_asymmetry(parents, asymmetry) -> np.ndarray:
    """Per joint the sum of ``asymmetry`` along its chain to the root, (J,): a bound
    on how far forward kinematics of the mirrored motion lands from the mirrored
    positions (rotations keep lengths)."""
    out = np.array(asymmetry, float, copy=True)
    for k, p in enumerate(parents):
        if p >= 0:
            out[k] += out[p]
    return out


# ---- rig files ----------------------------------------------------------------------------

_SHORTHANDS = {"-x": SAGITTAL, "-y": np.diag([1.0, -1.0, 1.0]),
               "-z": np.diag([1.0, 1.0, -1.0]), "-I": -np.eye(3)}
_AXIS_UNIT = {"x": 0, "y": 1, "z": 2}


@dataclass(frozen=True)
class RigSpec:
    """A rig file: ``roles`` role -> joint, ``twins`` joint -> joint as written,
    ``mirror`` joint -> 3×3 reflection (nested tuples, rows), ``optional`` joints
    that may be absent from a skeleton the rig is used on. ``path`` and ``lines``
    ((table, key) -> line) only place errors."""

    name: str | None = None
    roles: dict = field(default_factory=dict)
    twins: dict = field(default_factory=dict)
    mirror: dict = field(default_factory=dict)
    optional: tuple = ()
    path: str | None = field(default=None, compare=False)
    lines: dict = field(default_factory=dict, compare=False, repr=False)

    def joints(self) -> set[str]:
        """Every joint the file names."""
        return (set(self.roles.values()) | set(self.twins) | set(self.twins.values())
                | set(self.mirror))

    def line(self, table: str, key: str) -> int | None:
        return self.lines.get((table, key))


_KEY_LINE = re.compile(r"""^\s*(?:"((?:[^"\\]|\\.)*)"|'([^']*)'|([A-Za-z0-9_-]+))\s*=""")
_TABLE_LINE = re.compile(r"^\s*\[\s*([A-Za-z0-9_-]+)\s*\]")


def _key_lines(text: str) -> dict:
    out, table = {}, ""
    for n, line in enumerate(text.splitlines(), start=1):
        if m := _TABLE_LINE.match(line):
            table = m.group(1)
        elif m := _KEY_LINE.match(line):
            key = next(g for g in m.groups() if g is not None)
            out.setdefault((table, key), n)
    return out


def _matrix(value, fail) -> np.ndarray:
    if isinstance(value, str):
        if value.strip() in _SHORTHANDS:
            return _SHORTHANDS[value.strip()].copy()
        words = value.split()
        m = np.zeros((3, 3))
        for col, word in enumerate(words):
            sign, axis = (-1.0, word[1:]) if word.startswith("-") else (1.0, word.lstrip("+"))
            if axis not in _AXIS_UNIT or len(words) != 3:
                fail(f"mirror {value!r} is not a matrix, \"-x\", \"-y\", \"-z\", \"-I\" "
                     f"or three signed axes such as \"y x z\"")
            m[_AXIS_UNIT[axis], col] = sign
        return m
    try:
        m = np.array(value, dtype=float)
    except (TypeError, ValueError):
        m = None
    if m is None or m.shape != (3, 3):
        fail("a mirror matrix is three rows of three numbers")
    return m


def _check_reflection(m: np.ndarray, fail) -> None:
    if not np.all(np.isfinite(m)) or np.abs(m @ m.T - np.eye(3)).max() > 1e-6:
        fail("the mirror matrix is not orthogonal")
    if np.linalg.det(m) > 0:
        fail("the mirror matrix has determinant +1: a rotation, not a reflection")


def parse_rig(text: str, path: str | None = None) -> RigSpec:
    """Parse rig-file TOML (see the module docstring). Raises :class:`ParseError`
    with file and line for bad TOML, an unknown role, a joint given two roles, a
    mirror that is not an orthogonal det −1 matrix, or twins that do not pair
    symmetrically; whether the joints exist is checked by :func:`resolve_rig`."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        m = re.search(r"line (\d+)", str(error))
        raise ParseError(f"not a rig file: {error}", file=path,
                         line=int(m.group(1)) if m else None) from None
    lines = _key_lines(text)

    def failer(table, key):
        def fail(message):
            raise ParseError(message, file=path, line=lines.get((table, key)))
        return fail

    unknown = set(data) - {"name", "optional", "roles", "twins", "mirror"}
    if unknown:
        key = sorted(unknown)[0]
        failer("", key)(f"unknown key {key!r}; a rig file has name, optional, "
                        "[roles], [twins] and [mirror]")
    name = data.get("name")
    if name is not None and not isinstance(name, str):
        failer("", "name")("name must be a string")
    optional = data.get("optional", [])
    if not isinstance(optional, list) or not all(isinstance(j, str) for j in optional):
        failer("", "optional")("optional must be a list of joint names")
    tables = {}
    for table in ("roles", "twins", "mirror"):
        value = data.get(table, {})
        if not isinstance(value, dict):
            failer("", table)(f"{table} must be a table")
        tables[table] = value

    roles, seen = {}, {}
    for role, joint in tables["roles"].items():
        fail = failer("roles", role)
        if role not in ROLE_BY_NAME:
            fail(f"unknown role {role!r}; roles are {', '.join(ROLE_BY_NAME)}")
        if not isinstance(joint, str):
            fail(f"role {role} must name a joint")
        if joint in seen:
            fail(f"joint {joint} has two roles, {seen[joint]} and {role}")
        seen[joint] = role
        roles[role] = joint

    twins = {}
    for joint, other in tables["twins"].items():
        fail = failer("twins", joint)
        if not isinstance(other, str):
            fail(f"the twin of {joint} must be a joint name")
        back = tables["twins"].get(other)
        if back is not None and back != joint:
            fail(f"twins are not symmetric: {joint} = {other} but {other} = {back}")
        claims = [j for j, o in tables["twins"].items() if o == other and j != joint]
        if claims and other != joint:
            fail(f"twins are not symmetric: {joint} and {claims[0]} both pair with {other}")
        twins[joint] = other

    mirror = {}
    for joint, value in tables["mirror"].items():
        fail = failer("mirror", joint)
        m = _matrix(value, fail)
        _check_reflection(m, fail)
        mirror[joint] = tuple(tuple(float(x) for x in row) for row in m)
    for joint, m in mirror.items():
        other = twins.get(joint, joint)
        fail = failer("mirror", joint)
        if other == joint:
            continue
        if other in mirror and not np.allclose(np.array(mirror[other]), np.array(m).T):
            fail(f"the mirrors of twins {joint} and {other} must be each other's transpose")
    return RigSpec(name=name, roles=roles, twins=twins, mirror=mirror,
                   optional=tuple(optional), path=path, lines=lines)


def _toml_string(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _matrix_text(m) -> str:
    m = np.array(m, float)
    for short, value in _SHORTHANDS.items():
        if np.array_equal(m, value):
            return _toml_string(short)
    if any(np.array_equal(m, p) for p in _PERMS):
        words = []
        for col in range(3):
            row = int(np.argmax(np.abs(m[:, col])))
            words.append(("-" if m[row, col] < 0 else "") + "xyz"[row])
        return _toml_string(" ".join(words))
    return "[" + ", ".join("[" + ", ".join(repr(float(x)) for x in row) + "]"
                           for row in m) + "]"


def rig_text(spec: RigSpec) -> str:
    """The rig file as TOML text; :func:`parse_rig` reads it back to an equal spec."""
    out = []
    if spec.name is not None:
        out.append(f"name = {_toml_string(spec.name)}")
    if spec.optional:
        out.append("optional = [" + ", ".join(_toml_string(j) for j in spec.optional) + "]")
    for table, entries, text in (
            ("roles", spec.roles, _toml_string),
            ("twins", spec.twins, _toml_string),
            ("mirror", spec.mirror, _matrix_text)):
        if entries:
            out.append(f"\n[{table}]")
            keys = entries if table != "roles" else [r.name for r in ROLES if r.name in entries]
            for key in keys:
                out.append(f"{_toml_string(key)} = {text(entries[key])}")
    return "\n".join(out) + "\n"


@functools.lru_cache(maxsize=1)
def builtin_rigs() -> tuple[RigSpec, ...]:
    """The rig files shipped in ``bmsdb/rigs/`` (Bandai-Namco, iClone CC), read
    once per process (an ingest asks for every BVH file; the specs are frozen)."""
    folder = resources.files("bmsdb") / "rigs"
    return tuple(parse_rig(f.read_text(encoding="utf-8"), path=f"bmsdb/rigs/{f.name}")
                 for f in sorted(folder.iterdir(), key=lambda f: f.name)
                 if f.name.endswith(".toml"))


def match_builtin(names) -> RigSpec | None:
    """The built-in rig whose every (non-optional) joint is in ``names``; the one
    naming the most joints when several fit. None when none does."""
    present = set(names)
    fitting = [s for s in builtin_rigs() if s.joints() - set(s.optional) <= present]
    return max(fitting, key=lambda s: len(s.joints()), default=None)


# ---- resolving a rig ---------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class Rig:
    """Twins, roles and mirror of one skeleton, and where each came from.

    ``twins`` (J,) int; ``roles`` role -> joint name; ``reflections`` (J, 3, 3) M_j;
    ``root_frame`` (3, 3) the root role joint's canonical frame A (identity when the
    rig has no root, legs or spine to define it); ``ambiguous`` (J,) joints whose M
    the rest pose alone does not settle; ``asymmetry`` (J,) ‖M_p·o_j − o_twin(j)‖.
    Sources: ``twin_source`` per joint ("names", "rig file", "unpaired"),
    ``role_source`` per role ("names", "structure", "rig file"), ``mirror_source``
    per joint ("rig file", "rest pose", "motion", "default": a tie left to the
    preference order S_w, −I, diagonal). ``spec`` is the rig file used, if any."""

    name: str
    names: tuple
    twins: np.ndarray
    roles: dict
    reflections: np.ndarray
    root_frame: np.ndarray
    ambiguous: np.ndarray
    asymmetry: np.ndarray
    twin_source: tuple
    role_source: dict
    mirror_source: tuple
    spec: RigSpec | None = None

    def joint_set(self, joint_set: str) -> tuple[str, ...]:
        """Joint names of a role joint set on this rig (missing roles left out)."""
        return role_joints(self.roles, joint_set)


def _unknown_joint(spec: RigSpec, table: str, key: str, joint: str):
    return ParameterError(f"the rig names joint {joint!r}, which this skeleton lacks",
                          file=spec.path, line=spec.line(table, key))


def _spec_twins(names, twins, spec: RigSpec):
    index = {n: k for k, n in enumerate(names)}
    twins = twins.copy()
    source = ["names" if t != k else "unpaired" for k, t in enumerate(twins)]
    for joint, other in spec.twins.items():
        if joint not in index or other not in index:
            if {joint, other} <= set(spec.optional) | set(index):
                continue
            raise _unknown_joint(spec, "twins", joint, other if joint in index else joint)
        a, b = index[joint], index[other]
        for k in (a, b):          # undo what names paired them with
            twins[twins[k]] = twins[k]
            source[twins[k]] = "unpaired"
        twins[a], twins[b] = b, a
        source[a] = source[b] = "rig file"
    return twins, source


def _check_twin_structure(names, parents, twins) -> None:
    for k, p in enumerate(parents):
        t = twins[k]
        expected = -1 if p < 0 else twins[p]
        if parents[t] != expected:
            raise SkeletonError(f"twins {names[k]} and {names[t]} hang from joints that are "
                                f"not twins ({names[p] if p >= 0 else 'none'} and "
                                f"{names[parents[t]] if parents[t] >= 0 else 'none'})")


def _spec_reflections(names, twins, spec: RigSpec) -> dict[int, np.ndarray]:
    index = {n: k for k, n in enumerate(names)}
    out = {}
    for joint, m in spec.mirror.items():
        if joint not in index:
            if joint in spec.optional:
                continue
            raise _unknown_joint(spec, "mirror", joint, joint)
        k, m = index[joint], np.array(m, float)
        t = int(twins[k])
        where = dict(file=spec.path, line=spec.line("mirror", joint))
        if t == k and (not np.allclose(m, m.T) or abs(np.trace(m) - 1.0) > 1e-6):
            raise ParameterError(f"{joint} is its own twin, so its mirror must be a "
                                 "reflection (symmetric, one axis negated)", **where)
        if t in out and not np.allclose(out[t], m.T):
            raise ParameterError(f"the mirrors of twins {joint} and {names[t]} must be "
                                 "each other's transpose", **where)
        out[k] = m
        out.setdefault(t, m.T)
    return out


def _lateral_and_up(roles_idx, positions) -> tuple:
    r = roles_idx["root"]
    lateral = None
    for role in ("hip", "shoulder", "clavicle", "knee", "ankle", "elbow"):
        if f"left_{role}" in roles_idx and f"right_{role}" in roles_idx:
            lateral = positions[roles_idx[f"left_{role}"]] - positions[roles_idx[f"right_{role}"]]
            break
    chain = [roles_idx[x] for x in JOINT_SETS["spine"] if x in roles_idx]
    reach = [np.linalg.norm(positions[k] - positions[r]) for k in chain]
    far = [k for k, d in zip(chain, reach) if d > 1e-2 * max(reach, default=0.0)]
    up = positions[far[0]] - positions[r] if far else None
    return lateral, up


def _headings(global_rotations, root: int, frame: np.ndarray) -> np.ndarray:
    g = np.asarray(global_rotations, float)[:, root] @ frame
    return heading_angle(matrix_to_quaternion(g))


def resolve_rig(names, parents, offsets, end_sites, spec: RigSpec | None = None, *,
                global_rotations=None, builtin: bool = True,
                tolerance: float = 0.5) -> Rig:
    """Twins, roles, reflections and root frame of a skeleton.

    ``spec`` (a rig file) wins where it speaks; without one a built-in rig
    recognised by its joint names is used (``builtin=False`` turns that off). Then
    twins come from the names, roles from names and structure, reflections from
    the rest pose; where the rest pose leaves a tie, ``global_rotations`` (N, J, 3, 3,
    the clip's global frames, optional; or a function giving them, called only
    when there is a tie) break it by the heading-free motion estimate, else the
    preference order S_w, −I, diagonal decides.
    (J,), (J,), (J, 3), (J, 3) -> Rig."""
    names = tuple(names)
    parents = np.asarray(parents, dtype=np.int64)
    offsets = np.asarray(offsets, float)
    end_sites = np.asarray(end_sites, float)
    n = len(names)
    if parents.shape != (n,) or offsets.shape != (n, 3) or end_sites.shape != (n, 3):
        raise ParameterError(f"a rig needs (J,) names and parents and (J, 3) offsets and end "
                             f"sites, got {n}, {parents.shape}, {offsets.shape}, {end_sites.shape}")
    if spec is None:  # the rest pose alone decides it: the same for every take of a rig
        key = (names, parents.tobytes(), offsets.tobytes(), end_sites.tobytes(), builtin,
               tolerance)
        rest = _REST_RIGS.get(key)
        if rest is None:
            rest = _REST_RIGS[key] = _rest_rig(names, parents, offsets, end_sites, None,
                                               builtin, tolerance)
            while len(_REST_RIGS) > 64:
                _REST_RIGS.pop(next(iter(_REST_RIGS)))
    else:
        rest = _rest_rig(names, parents, offsets, end_sites, spec, builtin, tolerance)
    spec, twins, twin_source, roles, role_source, candidates, ambiguous, reflections, \
        mirror_source, roles_idx, frame = rest
    twins, ambiguous, frame = twins.copy(), ambiguous.copy(), frame.copy()
    reflections, mirror_source = reflections.copy(), list(mirror_source)
    if global_rotations is not None and any(s == "default" for s in mirror_source):
        if callable(global_rotations):
            global_rotations = global_rotations()
        headings, world = None, None
        if "root" in roles_idx:
            r = roles_idx["root"]
            headings = _headings(global_rotations, r, frame)
            world = np.array([k in _ancestors(parents, r)[1:] for k in range(n)])
        means = motion_reflection_means(global_rotations, twins, headings, world_joints=world)
        mirrored_as_world = _mirrored_as_world(parents, reflections)
        for k in range(n):
            if mirror_source[k] == "default" and twins[k] >= k and not mirrored_as_world[k]:
                reflections[k] = _closest(candidates[k], means[k])
                reflections[twins[k]] = reflections[k].T
                mirror_source[k] = mirror_source[twins[k]] = "motion"
        frame = _root_frame_of(roles_idx, names, parents, offsets, twins, reflections)
    return Rig(name=(spec.name if spec is not None and spec.name else "from names"),
               names=names, twins=twins, roles=dict(roles), reflections=reflections,
               root_frame=frame, ambiguous=ambiguous,
               asymmetry=offset_asymmetry(parents, offsets, twins, reflections),
               twin_source=tuple(twin_source), role_source=dict(role_source),
               mirror_source=tuple(mirror_source), spec=spec)


#: What the rest pose alone gives of a rig with no rig file, by its skeleton: an
#: ingest reads thousands of takes of one rig.
_REST_RIGS: dict = {}


def _rest_rig(names, parents, offsets, end_sites, spec, builtin, tolerance) -> tuple:
    """The part of :func:`resolve_rig` that the motion does not enter."""
    n = len(names)
    if spec is None and builtin:
        spec = match_builtin(names)
    twins = find_twins(names)
    twin_source = ["names" if t != k else "unpaired" for k, t in enumerate(twins)]
    if spec is not None:
        twins, twin_source = _spec_twins(names, twins, spec)
    _check_twin_structure(names, parents, twins)

    fixed = {}
    if spec is not None:
        for role, joint in spec.roles.items():
            if joint in names:
                fixed[role] = joint
            elif joint not in spec.optional:
                raise _unknown_joint(spec, "roles", role, joint)
    roles, role_source = _find_roles(names, parents, offsets, twins, fixed)

    candidates, fits = reflection_candidates(parents, offsets, end_sites, twins,
                                             tolerance=tolerance)
    ambiguous = np.array([len(c) > 1 for c in candidates]) | ~fits
    given = _spec_reflections(names, twins, spec) if spec is not None else {}
    reflections = np.array([given.get(k, candidates[k][0]) for k in range(n)])
    mirror_source = ["rig file" if k in given else "default" if ambiguous[k] else "rest pose"
                     for k in range(n)]

    index = {nm: k for k, nm in enumerate(names)}
    roles_idx = {r: index[j] for r, j in roles.items()}
    frame = _root_frame_of(roles_idx, names, parents, offsets, twins, reflections)
    return (spec, np.asarray(twins), tuple(twin_source), roles, role_source, candidates,
            ambiguous, reflections, tuple(mirror_source), roles_idx, frame)


def _mirrored_as_world(parents, reflections) -> np.ndarray:
    """(J,) bool: joints that, with every ancestor, mirror by S_w. A BVH joint's
    frame is parallel to the world's in the zero pose, so where the zero pose fits
    S_w down the chain, S_w is the mirror image itself (it maps the zero pose to
    itself); a tie among its candidates is then only a twist about a bone that
    lies along one axis, and the motion, which may not be symmetric (a dance), is
    not asked (it twisted CMU's arms by 90° on 05_11 written as BVH)."""
    world = [np.array_equal(m, SAGITTAL) for m in reflections]
    return np.array([all(world[a] for a in _ancestors(parents, k)) for k in range(len(parents))])


def _root_frame_of(roles_idx, names, parents, offsets, twins, reflections) -> np.ndarray:
    if "root" not in roles_idx:
        return np.eye(3)
    r = roles_idx["root"]
    if twins[r] != r:
        raise SkeletonError(f"the root {names[r]} has a twin, {names[twins[r]]}")
    lateral, up = _lateral_and_up(roles_idx, rest_positions(parents, offsets))
    if lateral is None or up is None:
        return np.eye(3)
    return root_frame(reflections[r], lateral, up)
