"""How symmetric a walk is, body part by body part, read from Z* (paper §4.5, §5.1).

A healthy gait is anti-phase motion: the pose at time t comes back mirrored half
a stride later, so Z* has a bright band parallel to the identity axis at T/2
while Z has its stripes at the stride T (DESIGN.md §4). How that band weakens or
moves says where and how a walk is asymmetric, per body part, with no markers
placed for a gait model and no foot-contact events.

**Gait cycle.** The stride T comes from Z's lag profile of the pelvis and legs
(:func:`bmsdb.spectra.gait_cycle`; arms and head may do anything meanwhile); its
spread is the standard deviation over half-stride blocks of the lag where Z
peaks near T. A clip is a gait when the stride lies in [``MIN_STRIDE_S``,
``MAX_STRIDE_S``], the clip holds at least ``MIN_CYCLES`` strides, Z*'s band
sits near an odd multiple of half the stride, and the legs move
(``GAIT_MIN_LEG_RANGE_DEG``) in anti-phase (band phase ½ ± ``GAIT_PHASE_TOLERANCE``,
strength ≥ ``GAIT_MIN_STRENGTH``; a limp is still a gait). Otherwise the report
says ``gait: false`` with the reason, and gives no numbers.

**Per part** (joint sets by role, :data:`PARTS`, so they mean the same on every
rig), with q the part's states, q* their mirror image, S(a, b) = mean over the
part's joints of ``|a·b|`` (the paper's similarity) and θ(·) the equivalent angle:

* ``z(k)``  = mean over frames i of S(q(i), q(i+k)) over all the part's joints;
* ``m(k)``  = the same of S(q(i), q*(i+k)) over its left and central joints only,
  so that a left-right delay moves the band instead of blurring it: the left
  knee's pose comes back on the right knee after ``m``'s peak lag;
* band lag b = argmax of m on [T/4, 3T/4]; the part's repeat lag T' = argmax of
  z on [3T/4, 5T/4] (sub-frame, by the parabola through the neighbours);
* **phase** = b / T (0.5 for a symmetric gait);
* **strength** = 1 − θ_mir / θ_half, clipped to [0, 1]: Z* on the band against
  Z there, with θ_mir = θ(1 − m(b)) the mismatch between a pose and the mirrored
  pose half a stride later and θ_half = θ(1 − z(b)) that between the pose and the
  unmirrored pose then: 1 when the mirror matches exactly, 0 when it matches no
  better than the unmirrored pose (no anti-phase). θ_rep = θ(1 − z(T')), the
  walk's own cycle-to-cycle mismatch, is reported beside it;
* **symmetry** = strength × max(0, 1 − |phase − ½| / :data:`PHASE_SPAN`): a band a
  sixth of a stride off half the stride counts as no anti-phase at all;
* **ci**: a 95 % interval of the symmetry by block bootstrap: the frames cut
  into consecutive blocks of half a stride, drawn with replacement
  (:data:`BOOTSTRAP` resamples, fixed seed).

**Classic indices** (a gait lab's, from the same clip, joint angles from joint
centres so every rig reads the same): Robinson et al.'s symmetry index
``SI = 100·(X_R − X_L) / (½(X_R + X_L))`` (%, signed: positive means the right is
larger; 0 symmetric) on each joint's range of motion and on the step times, and
Plotnik et al.'s phase coordination index ``PCI = φ_CV + 100·φ_ABS/180`` (%, 0
perfectly coordinated) from heel strikes found from the ankles' height and speed.

Pure: a clip (or arrays) in, plain data out; nothing is read, written or printed.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import BmsdbError, ParameterError
from .kinematics import joint_centres, mirror_permutation, mirror_states
from .rig import JOINT_SETS, ROLE_BY_NAME
from .spectra import equivalent_angle, gait_cycle

#: Body parts by role, coarse to fine. ``body`` is the paper's whole set.
PARTS: dict[str, tuple[str, ...]] = {
    "body": JOINT_SETS["paper"],
    "legs": ("left_hip", "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle"),
    "hips": ("left_hip", "right_hip"),
    "knees": ("left_knee", "right_knee"),
    "arms": ("left_shoulder", "right_shoulder", "left_elbow", "right_elbow"),
    "spine": JOINT_SETS["spine"],
}
#: A part and the parts it contains: the affected part is named as coarse as the
#: evidence allows (a whole leg delayed is "legs", one knee scaled "knees").
SUBPARTS = {"legs": ("hips", "knees")}
#: A band displaced from half the stride by this fraction of it counts as no
#: anti-phase at all (the symmetry falls linearly to 0 there).
PHASE_SPAN = 1.0 / 6.0
#: The analysis rate: clips above it are decimated by a whole factor.
ANALYSIS_FPS = 60.0
MIN_STRIDE_S = 0.5
MAX_STRIDE_S = 2.5
MIN_CYCLES = 1.5
#: What makes a clip a gait: the body's and the legs' band phase within ½ ± this ...
GAIT_PHASE_TOLERANCE = 0.1
#: ... and the legs' (a limp is still a gait: only a clear anti-phase is asked for) ...
GAIT_MIN_STRENGTH = 0.25
#: ... with the legs' pose half a stride on at least this far away (°).
GAIT_MIN_LEG_RANGE_DEG = 8.0
#: Symmetry below which a part counts as affected.
#: (The body and spine are not judged: on the real walks here a constant lean or
#: turn of the head outweighs the spine's small anti-phase swing.)
AFFECTED_BELOW = {"legs": 0.58, "hips": 0.45, "knees": 0.65, "arms": 0.3}
#: The coarse part is named when all its parts' indices lie within this of each other.
COARSE_MARGIN = 0.08
BOOTSTRAP = 200
SEED = 17
#: Joint angles for the classic indices: (name, kind, roles...).
ANGLES = (("hip", "segment", "hip", "knee"), ("knee", "between", "hip", "knee", "ankle"),
          ("ankle", "between", "knee", "ankle", "toes"),
          ("shoulder", "segment", "shoulder", "elbow"),
          ("elbow", "between", "shoulder", "elbow", "wrist"))
CURVE_POINTS = 101


def _refine(profile: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Sub-frame peak positions by the parabola through each peak's neighbours.
    profile (B, L), k (B,) int -> (B,) float."""
    rows = np.arange(profile.shape[0])
    inner = (k > 0) & (k < profile.shape[1] - 1)
    kc = np.clip(k, 1, profile.shape[1] - 2)
    left, mid, right = (profile[rows, kc - 1], profile[rows, kc], profile[rows, kc + 1])
    curv = left - 2.0 * mid + right
    shift = np.where(inner & (curv < 0), 0.5 * (left - right) / np.where(curv < 0, curv, -1.0),
                     0.0)
    return k + np.clip(shift, -0.5, 0.5)


def _peak(profile: np.ndarray, lo: float, hi: float):
    """Highest value of each row on lags [lo, hi] (whole lags): (B, L) ->
    (lag (B,) float, value (B,))."""
    a = max(int(np.ceil(lo)), 0)
    b = min(int(np.floor(hi)), profile.shape[1] - 1)
    if b < a:
        raise ParameterError(f"no lags in [{lo:.1f}, {hi:.1f}]")
    k = a + np.argmax(profile[:, a:b + 1], axis=1)
    lag = _refine(profile, k)
    k0 = np.clip(np.floor(lag).astype(np.intp), 0, profile.shape[1] - 2)
    frac = lag - k0
    rows = np.arange(profile.shape[0])
    return lag, (1 - frac) * profile[rows, k0] + frac * profile[rows, k0 + 1]


def _angle(similarity) -> np.ndarray:
    return equivalent_angle(1.0 - np.asarray(similarity))


@dataclass(frozen=True)
class PartFigures:
    """One part's figures (module docstring), per bootstrap row or the estimate."""

    strength: np.ndarray
    phase: np.ndarray
    symmetry: np.ndarray
    band_lag: np.ndarray
    theta_mirror: np.ndarray
    theta_repeat: np.ndarray
    theta_half: np.ndarray


def part_figures(z: np.ndarray, m: np.ndarray, stride: float) -> PartFigures:
    """Strength, phase and symmetry from lag profiles: z, m (B, L) with lags
    0..L−1 frames (L > 5T/4), stride T in frames. -> PartFigures of (B,)."""
    z, m = np.atleast_2d(z), np.atleast_2d(m)
    band, m_band = _peak(m, stride / 4, 3 * stride / 4)
    _, z_repeat = _peak(z, 3 * stride / 4, 5 * stride / 4)
    rows = np.arange(z.shape[0])
    k0 = np.floor(band).astype(np.intp)
    frac = band - k0
    z_band = (1 - frac) * z[rows, k0] + frac * z[rows, k0 + 1]
    theta_mir, theta_rep, theta_half = _angle(m_band), _angle(z_repeat), _angle(z_band)
    # how much of the way from Z at the band (the pose half a stride on, unmirrored)
    # to a perfect match the mirrored pose comes
    strength = np.clip(1.0 - theta_mir / np.maximum(theta_half, 1e-9), 0.0, 1.0)
    phase = band / stride
    symmetry = strength * np.clip(1.0 - np.abs(phase - 0.5) / PHASE_SPAN, 0.0, 1.0)
    return PartFigures(strength, phase, symmetry, band, theta_mir, theta_rep, theta_half)


def block_lag_sums(q: np.ndarray, qb: np.ndarray, max_lag: int, block: int,
                   groups: list[list[int]]) -> tuple[np.ndarray, np.ndarray]:
    """Sums over blocks of frames of each group's mean ``|q_j(i)·qb_j(i+k)|``.

    q, qb (N, J, 4); frames i = 0..N−max_lag−1 cut into consecutive blocks of
    ``block`` frames (the last may be shorter); groups: slot lists. ->
    (sums (G, B, max_lag + 1), frames per block (B,)). Memory O(G·B·max_lag + N·J),
    so clips of any length."""
    n = q.shape[0] - max_lag
    if n < 1:
        raise ParameterError(f"{q.shape[0]} frames hold no lag of {max_lag}")
    starts = np.arange(0, n, max(1, int(block)))
    means = np.zeros((q.shape[1], len(groups)))   # each group's mean as one product
    for g, slots in enumerate(groups):
        np.add.at(means[:, g], slots, 1.0 / len(slots))
    sums = np.empty((len(groups), starts.size, max_lag + 1))
    head = q[:n]
    for k in range(max_lag + 1):
        dots = np.abs(np.einsum("nja,nja->nj", head, qb[k:k + n]))
        sums[:, :, k] = np.add.reduceat(dots @ means, starts, axis=0).T
    return sums, np.diff(np.append(starts, n)).astype(float)


def bootstrap_counts(blocks: int, count: int, seed: int = SEED) -> np.ndarray:
    """How often each block is drawn in ``count`` bootstrap resamples of
    ``blocks`` blocks with replacement: (count + 1, blocks), row 0 all ones
    (the estimate itself)."""
    rng = np.random.default_rng(seed)
    draws = rng.integers(0, blocks, size=(count, blocks))
    counts = np.zeros((count, blocks))
    np.add.at(counts, (np.repeat(np.arange(count), blocks), draws.ravel()), 1.0)
    return np.vstack([np.ones(blocks), counts])


# ---- gait events and joint angles (the classic view) -----------------------------------

def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 1e-12, n, 1.0)


def _between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle (°) between directions a and b, (N, 3) -> (N,)."""
    return np.degrees(np.arccos(np.clip(np.sum(_unit(a) * _unit(b), axis=1), -1.0, 1.0)))


def joint_angles(centres: dict[str, np.ndarray]) -> dict[str, dict[str, np.ndarray]]:
    """Flexion angles (°) per joint and side from joint centres by role, each
    (N, 3) metres, Y up: ``hip``/``shoulder`` the segment's swing forward in the
    pelvis's sagittal plane, ``knee``/``elbow``/``ankle`` the bend between the two
    segments (0 straight). -> {angle: {"left": (N,), "right": (N,)}}; an angle
    whose roles are missing is left out."""
    out: dict[str, dict[str, np.ndarray]] = {}
    have = lambda *r: all(x in centres for x in r)  # noqa: E731
    if not have("left_hip", "right_hip"):
        return out
    left = _unit(centres["left_hip"] - centres["right_hip"])
    up = np.broadcast_to(np.array([0.0, 1.0, 0.0]), left.shape)
    forward = _unit(np.cross(left, up))
    for name, kind, *roles in ANGLES:
        sides = {}
        for side in ("left", "right"):
            r = [f"{side}_{x}" for x in roles]
            if not have(*r):
                break
            if kind == "segment":
                d = centres[r[1]] - centres[r[0]]
                sides[side] = np.degrees(np.arctan2(np.sum(d * forward, axis=1),
                                                    -np.sum(d * up, axis=1)))
            else:
                sides[side] = _between(centres[r[1]] - centres[r[0]],
                                       centres[r[2]] - centres[r[1]])
        if len(sides) == 2:
            out[name] = sides
    return out


def heel_strikes(ankle: np.ndarray, fps: float) -> np.ndarray:
    """Frames where a foot lands: (N, 3) metres of its ankle, Y up -> (K,) int.

    The foot is on the ground while its ankle is within 30 % of its height range
    of its lowest and moves slower than 30 % of its fast (95th percentile)
    horizontal speed; a strike is the start of such a stretch of at least 0.1 s
    after at least 0.1 s off the ground."""
    h = ankle[:, 1]
    speed = np.linalg.norm(np.gradient(ankle[:, [0, 2]], axis=0), axis=1) * fps
    low, high = np.percentile(h, [2, 98])
    fast = np.percentile(speed, 95)
    down = (h - low < 0.3 * max(high - low, 1e-6)) & (speed < 0.3 * max(fast, 1e-6))
    edges = np.flatnonzero(np.diff(np.concatenate([[0], down.astype(np.int8), [0]])))
    runs = edges.reshape(-1, 2)
    shortest = max(1, int(round(0.1 * fps)))
    runs = runs[(runs[:, 1] - runs[:, 0]) >= shortest]
    strikes = [int(s) for k, (s, _) in enumerate(runs)
               if s > 0 and (k == 0 or s - runs[k - 1][1] >= shortest)]
    return np.array(strikes, dtype=np.intp)


def robinson_index(left: float, right: float) -> float | None:
    """Robinson et al. (1987): 100·(X_R − X_L) / (½(X_R + X_L)) in %; None when
    both are zero."""
    mean = 0.5 * (left + right)
    return None if abs(mean) < 1e-12 else float(100.0 * (right - left) / mean)


def phase_coordination(left: np.ndarray, right: np.ndarray) -> dict | None:
    """Plotnik et al. (2007): φ_i = 360·(t_R − t_L,i) / (t_L,i+1 − t_L,i) for each
    right strike between two left ones (times, any unit, sorted), φ_ABS = mean
    |φ − 180|, φ_CV = 100·sd/mean, PCI = φ_CV + 100·φ_ABS/180 (%). None with fewer
    than two φ."""
    phis = []
    for a, b in zip(left[:-1], left[1:]):
        inside = right[(right > a) & (right < b)]
        if inside.size == 1:
            phis.append(360.0 * (inside[0] - a) / (b - a))
    if len(phis) < 2:
        return None
    phi = np.array(phis)
    absolute = float(np.mean(np.abs(phi - 180.0)))
    cv = float(100.0 * np.std(phi, ddof=1) / np.mean(phi))
    return {"pci": cv + 100.0 * absolute / 180.0, "phi_deg": float(np.mean(phi)),
            "phi_abs_deg": absolute, "phi_cv": cv, "strides": len(phis)}


def step_times(left: np.ndarray, right: np.ndarray) -> dict[str, float | None]:
    """Mean step times (s) from heel strike times (s): a left step ends at a left
    strike and starts at the last right strike before it."""
    def steps(end, start):
        out = []
        for t in end:
            before = start[start < t]
            if before.size:
                out.append(t - before[-1])
        return float(np.mean(out)) if out else None
    return {"left": steps(left, right), "right": steps(right, left)}


def cycle_curve(signal: np.ndarray, starts, stride: float,
                points: int = CURVE_POINTS) -> np.ndarray | None:
    """The mean of a signal over strides starting at ``starts`` (frames, float),
    each resampled to ``points`` samples over one stride. (N,) -> (points,)."""
    grid = np.linspace(0.0, 1.0, points) * stride
    kept = [s + grid for s in starts if s >= 0 and s + stride <= signal.size - 1]
    if not kept:
        return None
    # every stride resampled in one call (interpolation is point by point)
    cycles = np.interp(np.concatenate(kept), np.arange(signal.size), signal)
    return np.mean(cycles.reshape(len(kept), points), axis=0)


# ---- the analysis of a clip -------------------------------------------------------------

@dataclass
class Symmetry:
    """The symmetry figures of a clip. :meth:`to_dict` is the report's JSON; the
    rest is what the HTML report draws (frames at the analysis rate ``fps``)."""

    clip: str
    gait: bool
    reason: str
    fps: float
    step: int
    frames: int
    stride: float | None = None
    stride_sd: float | None = None
    parts: list = field(default_factory=list)
    affected: dict | None = None
    classic: dict | None = None
    curves: dict = field(default_factory=dict)
    band: float | None = None

    @property
    def stride_s(self) -> float | None:
        return None if self.stride is None else self.stride / self.fps

    @property
    def cycles(self) -> int:
        return 0 if self.stride is None else int(self.frames // self.stride)

    def to_dict(self) -> dict:
        if not self.gait:
            return {"gait": False, "reason": self.reason, "stride_s": None, "cycles": 0,
                    "parts": [], "affected": None, "classic": None}
        return {"gait": True, "stride_s": _round(self.stride_s),
                "stride_sd_s": _round(self.stride_sd / self.fps), "cycles": self.cycles,
                "parts": [{k: p[k] for k in ("part", "symmetry", "strength", "phase", "ci")}
                          for p in self.parts],
                "affected": self.affected, "classic": self.classic}

    def summary(self) -> list[str]:
        """Plain-language sentences on what is asymmetric."""
        if not self.gait:
            return [f"No gait found ({self.reason}), so no symmetry figures."]
        out = [f"A gait of {self.cycles} strides of {self.stride_s:.2f} s "
               f"(± {self.stride_sd / self.fps:.2f} s)."]
        if self.affected is None:
            out.append("Every part is within its healthy range: the walk is symmetric.")
        else:
            a = self.affected
            part = next(p for p in self.parts if p["part"] == a["part"])
            why = ("its mirrored half-stride is displaced to "
                   f"{part['phase']:.2f} of the stride (one side late)"
                   if abs(part["phase"] - 0.5) > 0.03 else
                   "the mirrored pose half a stride later matches poorly")
            out.append(f"The {a['side']} {a['part']} look affected: symmetry "
                       f"{part['symmetry']:.2f} (95 % CI {part['ci'][0]:.2f}–{part['ci'][1]:.2f}); "
                       f"{why}.")
        for p in self.parts:
            if self.affected and p["part"] == self.affected["part"]:
                continue
            if p["part"] in AFFECTED_BELOW and p["symmetry"] < AFFECTED_BELOW[p["part"]]:
                out.append(f"The {p['part']} are also below their range "
                           f"(symmetry {p['symmetry']:.2f}).")
        return out


def _round(x, digits: int = 4):
    return None if x is None else round(float(x), digits)


def _part_slots(names_by_role: dict[str, int], roles) -> tuple[list[int], list[int]]:
    """The slots of a part's roles present, and those of its left and central roles."""
    slots = [names_by_role[r] for r in roles if r in names_by_role]
    source = [names_by_role[r] for r in roles
              if r in names_by_role and ROLE_BY_NAME[r].side != "right"]
    return slots, source


def _gait_reason(legs: PartFigures | None, mirror_ratio, stride, fps, frames) -> str:
    """Why a clip is no gait ("" when it is one)."""
    if stride is None:
        return "the motion does not repeat"
    if not MIN_STRIDE_S <= stride / fps <= MAX_STRIDE_S:
        return f"its cycle of {stride / fps:.2f} s is no stride"
    if frames / stride < MIN_CYCLES:
        return f"only {frames / stride:.1f} cycles"
    # Z*'s strongest band may be any odd multiple of half the stride
    if mirror_ratio is None or abs(mirror_ratio % 1.0 - 0.5) > GAIT_PHASE_TOLERANCE:
        where = "nowhere" if mirror_ratio is None else f"at {mirror_ratio:.2f} of the cycle"
        return f"the body's mirror band sits {where}, not at half"
    if legs is None:
        return "the rig has no legs by role"
    if legs.theta_half[0] < GAIT_MIN_LEG_RANGE_DEG:
        return "the legs hardly move"
    if abs(legs.phase[0] - 0.5) > GAIT_PHASE_TOLERANCE:
        return f"the legs' mirror band sits at {legs.phase[0]:.2f} of the cycle, not half"
    if legs.strength[0] < GAIT_MIN_STRENGTH:
        return f"the legs show no clear anti-phase (strength {legs.strength[0]:.2f})"
    return ""


def _fundamental(z: np.ndarray, stride: float, fps: float) -> float:
    """Z's highest peak can be two or three strides when the clip's strides vary;
    a peak near a half or a third of it nearly as high is the stride itself."""
    floor = z[: int(stride)].min()
    top = np.interp(stride, np.arange(z.size), z)
    for parts in (3, 2):
        guess = stride / parts
        if guess < MIN_STRIDE_S * fps:
            continue
        lag, value = _peak(z[None], 0.85 * guess, 1.15 * guess)
        inside = 0.85 * guess + 1 < lag[0] < 1.15 * guess - 1
        if inside and value[0] - floor >= 0.85 * (top - floor):
            return float(lag[0])
    return stride


def _side_of(left_range: float, right_range: float, phase: float) -> str:
    """The affected side: the side that lags when the band is displaced while both
    sides move alike (phase < ½: the right answers the left early, i.e. the left
    is late); else the side that moves less."""
    alike = abs(np.log(max(left_range, 1e-9) / max(right_range, 1e-9))) < 0.1
    if alike and abs(phase - 0.5) > 0.02:
        return "left" if phase < 0.5 else "right"
    return "left" if left_range < right_range else "right"


def clip_symmetry(clip, parts=None, *, bootstrap: int = BOOTSTRAP, seed: int = SEED,
                  classic: bool = True) -> Symmetry:
    """The symmetry figures of a clip (module docstring). ``parts``: names from
    :data:`PARTS` (default all); ``bootstrap``: resamples for the intervals."""
    parts = list(PARTS) if parts is None else list(parts)
    unknown = [p for p in parts if p not in PARTS]
    if unknown:
        raise ParameterError(f"unknown part {', '.join(unknown)}; choose from "
                             f"{', '.join(PARTS)}")
    sk = clip.skeleton
    roles = [r for r in dict.fromkeys(sum(PARTS.values(), ())) if r in sk.roles]
    names = tuple(sk.roles[r] for r in roles)
    step = max(1, int(round(clip.fps / ANALYSIS_FPS)))
    fps = clip.fps / step
    q_all, _ = clip.states(list(names), "heading-free")
    q_all = np.ascontiguousarray(q_all[::step])
    twins = mirror_permutation(sk, names)
    qm_all = mirror_states(q_all, twins)
    n = q_all.shape[0]
    slot = {r: k for k, r in enumerate(roles)}
    result = Symmetry(clip.name, False, "", fps, step, n)

    # the stride from the legs and pelvis: arms and head may do anything meanwhile
    gait_slots, _ = _part_slots(slot, ("root",) + PARTS["legs"])
    gait_twins = mirror_permutation(sk, [names[k] for k in gait_slots])
    if n < 8:
        result.reason = f"only {n} frames"
        return result
    cycle = gait_cycle(q_all[:, gait_slots], fps, twins=gait_twins,
                       max_lag=min(int(2 * n / 3), int(1.3 * MAX_STRIDE_S * fps)))
    stride = cycle.stride
    if stride is not None:
        stride = _fundamental(cycle.profiles.z, stride, fps)
    if stride is None or not MIN_STRIDE_S <= stride / fps <= MAX_STRIDE_S \
            or n / stride < MIN_CYCLES:
        result.reason = _gait_reason(None, cycle.mirror_ratio, stride, fps, n)
        return result

    max_lag = int(np.ceil(1.25 * stride)) + 1
    if n - max_lag < stride / 2:
        result.reason, result.stride = f"only {n / stride:.1f} cycles", stride
        return result
    # each part's joints for Z, its left and central ones for Z*, each side's for ranges
    names_of = {"z": {}, "m": {}, "left": {}, "right": {}}
    for part in dict.fromkeys(["legs", "body"] + parts):
        every, source = _part_slots(slot, PARTS[part])
        if every and source:
            names_of["z"][part], names_of["m"][part] = every, source
            for side in ("left", "right"):
                if _side_slots(slot, PARTS[part], side):
                    names_of[side][part] = _side_slots(slot, PARTS[part], side)
    z_groups = [gait_slots] + list(names_of["z"].values()) + list(names_of["left"].values()) \
        + list(names_of["right"].values())
    z_sums, per_block = block_lag_sums(q_all, q_all, max_lag, round(stride / 2), z_groups)
    m_sums, _ = block_lag_sums(q_all, qm_all, max_lag, round(stride / 2),
                               list(names_of["m"].values()))
    counts = bootstrap_counts(per_block.size, bootstrap, seed)

    def profile(sums, rows=counts):
        return (rows @ sums) / (rows @ per_block)[:, None]

    z_at = {part: z_sums[1 + k] for k, part in enumerate(names_of["z"])}
    m_at = {part: m_sums[k] for k, part in enumerate(names_of["m"])}

    def figures(part: str, resample: bool = True) -> PartFigures | None:
        if part not in z_at:
            return None
        rows = counts if resample else counts[:1]
        return part_figures(profile(z_at[part], rows), profile(m_at[part], rows), stride)

    legs = figures("legs", False)
    ratio = None if cycle.mirror_lag is None else cycle.mirror_lag / stride
    reason = _gait_reason(legs, ratio, stride, fps, n)
    result.stride = stride
    if reason:
        result.reason = reason
        return result
    result.gait = True
    result.band = float(figures("body", False).band_lag[0])
    # the Z stripe at the stride, half a stride at a time: where the poses recur
    per_block_z = z_sums[0] / per_block[:, None]
    recur, _ = _peak(per_block_z, 0.75 * stride, 1.25 * stride)
    result.stride_sd = float(np.std(recur, ddof=1)) if recur.size > 1 else 0.0
    side_ranges = {}
    offset = 1 + len(names_of["z"])
    side_rows = {side: {part: z_sums[offset + k + (len(names_of["left"]) if side == "right" else 0)]
                        for k, part in enumerate(names_of[side])} for side in ("left", "right")}
    upto = int(round(stride))
    for part in parts:
        f = figures(part)
        if f is None:
            continue
        lo, hi = np.percentile(f.symmetry[1:], [2.5, 97.5]) if bootstrap else (f.symmetry[0],) * 2
        result.parts.append({"part": part, "symmetry": _round(f.symmetry[0]),
                             "strength": _round(f.strength[0]), "phase": _round(f.phase[0]),
                             "ci": [_round(min(lo, f.symmetry[0])),
                                    _round(max(hi, f.symmetry[0]))],
                             "theta_mirror_deg": _round(f.theta_mirror[0], 2),
                             "theta_repeat_deg": _round(f.theta_repeat[0], 2),
                             "theta_half_deg": _round(f.theta_half[0], 2)})
        if part in side_rows["left"] and part in side_rows["right"]:
            # how far each side moves within a stride (°)
            side_ranges[part] = tuple(
                float(_angle(profile(side_rows[side][part], counts[:1])[0, 1:upto + 1].mean()))
                for side in ("left", "right"))
    result.affected = _affected(result.parts, side_ranges)
    if classic:
        result.classic, result.curves = _classic(clip, fps, step, stride, result.band)
    return result


def _side_slots(slot, roles, side) -> list[int]:
    return [slot[r] for r in roles if r in slot and ROLE_BY_NAME[r].side == side]


def _affected(parts: list[dict], side_ranges: dict) -> dict | None:
    """The part (as coarse as the evidence allows) and side most affected, or None."""
    sided = [p for p in parts if p["part"] in AFFECTED_BELOW and p["part"] in side_ranges]
    below = [p for p in sided if p["symmetry"] < AFFECTED_BELOW[p["part"]]]
    if not below:
        return None
    worst = min(below, key=lambda p: p["symmetry"] / AFFECTED_BELOW[p["part"]])
    by_name = {p["part"]: p for p in parts}
    for coarse, fine in SUBPARTS.items():
        values = [by_name[f]["symmetry"] for f in fine if f in by_name]
        if worst["part"] in fine and coarse in by_name and len(values) == len(fine) \
                and max(values) - min(values) <= COARSE_MARGIN:
            worst = by_name[coarse]
    left, right = side_ranges[worst["part"]]
    return {"side": _side_of(left, right, worst["phase"]), "part": worst["part"]}


def _classic(clip, fps: float, step: int, stride: float, band: float):
    """Robinson's indices on ranges of motion and step times, Plotnik's PCI, and
    the angle curves over a normalised cycle (left, and right half a cycle on)."""
    sk = clip.skeleton
    centres_all = joint_centres(sk, clip.positions)[::step]
    centres = {r: centres_all[:, sk.index[j]] for r, j in sk.roles.items()}
    angles = joint_angles(centres)
    rom = {}
    # every angle's percentiles in one call: a column's are those of the angle alone
    ranges = np.percentile(np.stack([sides[s] for sides in angles.values()
                                     for s in ("left", "right")], axis=1), [1, 99], axis=0)
    for k, name in enumerate(angles):
        (lo_l, lo_r), (hi_l, hi_r) = ranges[:, 2 * k:2 * k + 2]
        rom[name] = {"left_deg": _round(hi_l - lo_l, 2), "right_deg": _round(hi_r - lo_r, 2),
                     "si": _round(robinson_index(hi_l - lo_l, hi_r - lo_r), 2)}
    strikes = {side: (heel_strikes(centres[f"{side}_ankle"], fps)
                      if f"{side}_ankle" in centres else np.zeros(0, np.intp))
               for side in ("left", "right")}
    times = {s: v / fps for s, v in strikes.items()}
    steps = step_times(times["left"], times["right"])
    pci = phase_coordination(times["left"], times["right"])
    out = {"rom": rom,
           "step_time_s": {k: _round(v) for k, v in steps.items()},
           "step_time_si": (_round(robinson_index(steps["left"], steps["right"]), 2)
                            if None not in steps.values() else None),
           "pci": None if pci is None else {k: _round(v, 3) if k != "strides" else v
                                            for k, v in pci.items()},
           "heel_strikes": {s: int(v.size) for s, v in strikes.items()}}
    start = float(strikes["left"][0]) if strikes["left"].size else 0.0
    starts = start + stride * np.arange(-1, int(clip.frames / step / stride) + 1)
    curves = {}
    for name, sides in angles.items():
        left = cycle_curve(sides["left"], starts, stride)
        right = cycle_curve(sides["right"], starts + band, stride)
        if left is not None and right is not None:
            curves[name] = {"left": left, "right_shifted": right}
    return out, curves


def clip_gait_figures(clip) -> dict | None:
    """What the archive stores of a clip on ingest: :meth:`Symmetry.to_dict` for a
    gait, None otherwise or when the rig lacks the roles (never an error)."""
    try:
        result = clip_symmetry(clip)
    except BmsdbError:
        return None
    return result.to_dict() if result.gait else None
