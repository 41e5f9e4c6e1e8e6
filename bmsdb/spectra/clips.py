"""Spectra of clips: states, mirror permutation and weights resolved from the
clips' skeletons, then the pure functions. Nothing here reads or writes files
except :meth:`ClipSpectra.save_npz`, which writes what it holds."""
from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from ..kinematics import mirror_permutation
from .gait import GaitCycle, gait_cycle, rapidity, stillness_intervals
from .matrices import bilateral_spectra
from .metrics import check_metric, normalized_weights

#: Largest spectrum (Na·Nb values per array) held whole: 6000 × 6000 frames,
#: 288 MB per float64 array. Longer clips go through tiles and block means.
MAX_DIRECT_VALUES = 6000 * 6000


@dataclass(frozen=True)
class ClipStates:
    """What a spectrum of clips is computed from.

    ``a``, ``b``: (N, J, 4) states (b is a for a self-spectrum, ``is_self`` True);
    ``names`` the J joint names; ``twins`` (J,) the mirror permutation; ``weights``
    (J,) normalised; ``fps_a``, ``fps_b``; ``clip_a``, ``clip_b`` names.
    """

    a: np.ndarray
    b: np.ndarray
    names: tuple[str, ...]
    twins: np.ndarray
    weights: np.ndarray
    fps_a: float
    fps_b: float
    clip_a: str
    clip_b: str | None
    joints: object
    root: str

    @property
    def is_self(self) -> bool:
        return self.clip_b is None


def resolve_weights(weights, names) -> np.ndarray:
    """Weights as given per joint: None (equal), a sequence (one per joint, in
    joint order) or a mapping {joint name: weight} (unnamed joints weigh 1).
    -> normalised (J,). Unknown names raise ParameterError."""
    if isinstance(weights, Mapping):
        unknown = sorted(set(weights) - set(names))
        if unknown:
            raise ParameterError(f"weights name joints not in the set: {', '.join(unknown)}")
        weights = [float(weights.get(n, 1.0)) for n in names]
    return normalized_weights(weights, len(names))


def clip_states(clip_a, clip_b=None, *, joints="paper", root: str = "heading-free",
                weights=None) -> ClipStates:
    """States of one clip (or two) for a joint set and root mode, with the mirror
    permutation and weights. Two clips must resolve to the same joints."""
    a, names = clip_a.states(joints, root)
    b, names_b = (a, names) if clip_b is None else clip_b.states(joints, root)
    if names_b != names:
        only_a = sorted(set(names) - set(names_b))
        only_b = sorted(set(names_b) - set(names))
        raise ParameterError(
            f"clips {clip_a.name!r} and {clip_b.name!r} have different joint sets for "
            f"{joints!r}: only in the first {only_a or '-'}, only in the second "
            f"{only_b or '-'}" + ("" if only_a or only_b else " (same joints, other order)"))
    twins = mirror_permutation(clip_a.skeleton, names)
    return ClipStates(a, b, names, twins, resolve_weights(weights, names), clip_a.fps,
                      (clip_a if clip_b is None else clip_b).fps, clip_a.name,
                      None if clip_b is None else clip_b.name, joints, root)


@dataclass(frozen=True)
class ClipSpectra:
    """Z and Z* of a clip (or Z_AB and Z*_AB of two) with the parameters that made them.

    ``Z``, ``Zs``: (Na, Nb); Z*_AB is A against the mirror image of B.
    """

    Z: np.ndarray
    Zs: np.ndarray
    states: ClipStates
    metric: str

    @property
    def fps(self) -> float:
        return self.states.fps_a

    @property
    def frames(self) -> tuple[int, int]:
        return self.Z.shape

    def parameters(self) -> dict:
        s = self.states
        return {"clip": s.clip_a, "vs": s.clip_b, "metric": self.metric,
                "joints": s.joints if isinstance(s.joints, str) else "custom",
                "joint_names": list(s.names), "root": s.root,
                "weights": s.weights.tolist(), "fps": s.fps_a, "vs_fps": s.fps_b,
                "frames": int(self.Z.shape[0]), "vs_frames": int(self.Z.shape[1])}

    def save_npz(self, path) -> None:
        """Write ``Z``, ``Zs``, ``fps``, ``frames`` and the parameters (``metric``,
        ``joints``, ``joint_names``, ``root``, ``weights``, ``clip``; with a second
        clip also ``vs``, ``vs_fps``, ``vs_frames``) to an .npz file."""
        p = self.parameters()
        extra = {} if p["vs"] is None else {"vs": np.str_(p["vs"]), "vs_fps": p["vs_fps"],
                                            "vs_frames": p["vs_frames"]}
        with open(os.fspath(path), "wb") as f:
            np.savez(f, Z=self.Z, Zs=self.Zs, fps=p["fps"], frames=p["frames"],
                     metric=np.str_(p["metric"]), joints=np.str_(p["joints"]),
                     joint_names=np.array(p["joint_names"]), root=np.str_(p["root"]),
                     weights=np.asarray(p["weights"]), clip=np.str_(p["clip"]), **extra)


def clip_spectra(clip_a, clip_b=None, *, metric: str = "paper", joints="paper",
                 root: str = "heading-free", weights=None, dtype=np.float64,
                 max_values: int = MAX_DIRECT_VALUES) -> ClipSpectra:
    """Z and Z* of a clip, or Z_AB and Z*_AB of two clips, as whole arrays.

    ``joints``: a set name (paper, all, spine, legs, arms) or a list of bones;
    ``root``: heading-free (default), full or none; ``weights``: None, one per
    joint, or {joint: weight}. Refuses spectra of more than ``max_values`` values
    per array (use :func:`bmsdb.picture.clip_picture` or the tiles for long clips).
    """
    check_metric(metric)
    s = clip_states(clip_a, clip_b, joints=joints, root=root, weights=weights)
    n_values = s.a.shape[0] * s.b.shape[0]
    if n_values > max_values:
        raise ParameterError(
            f"a {s.a.shape[0]} × {s.b.shape[0]} spectrum is {n_values:,} values per array, "
            f"over the {max_values:,} held whole; compute it in tiles "
            "(bmsdb.spectra.spectrum_tiles) or as a picture")
    z, zs = bilateral_spectra(s.a, None if s.is_self else s.b, twins=s.twins,
                              metric=metric, weights=s.weights, dtype=dtype)
    return ClipSpectra(z, zs, s, metric)


def clip_rapidity(clip, *, metric: str = "paper", joints="paper", root: str = "heading-free",
                  weights=None, unit: str = "D/s") -> np.ndarray:
    """Rapidity of a clip per frame (see :func:`.gait.rapidity`). -> (N,)."""
    s = clip_states(clip, joints=joints, root=root, weights=weights)
    return rapidity(s.a, clip.fps, metric=metric, weights=s.weights, unit=unit)


def clip_stillness(clip, *, metric: str = "paper", joints="paper", root: str = "heading-free",
                   weights=None, **thresholds) -> np.ndarray:
    """Stillness intervals of a clip, (K, 2) frames (see :func:`.gait.stillness_intervals`;
    ``thresholds``: threshold, min_duration, smoothing)."""
    s = clip_states(clip, joints=joints, root=root, weights=weights)
    return stillness_intervals(s.a, clip.fps, metric=metric, weights=s.weights, **thresholds)


def clip_gait(clip, *, metric: str = "paper", joints="paper", root: str = "heading-free",
              weights=None, max_lag: int | None = None) -> GaitCycle:
    """Stride and Z*'s band of a clip (see :func:`.gait.gait_cycle`)."""
    s = clip_states(clip, joints=joints, root=root, weights=weights)
    return gait_cycle(s.a, clip.fps, twins=s.twins, metric=metric, weights=s.weights,
                      max_lag=max_lag)
