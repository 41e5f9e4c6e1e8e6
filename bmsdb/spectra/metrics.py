"""Joint metrics, weights, the chordal embedding and the equivalent angle.

Pure array code. N frames, J joints, a state is ``q`` of shape (N, J, 4): unit
quaternions (w, x, y, z) per joint. Weights are per joint, (J,), and enter every
metric normalised, ``wᵢ / Σw``.

Metrics (DESIGN.md §3), per joint, with the whole-body value the weighted mean:

* ``paper``:   D = 1 − |q·p|   = 1 − cos(θ/2)
* ``chordal``: D = 1 − (q·p)²  = sin²(θ/2) = ‖R₁ − R₂‖²_F / 8

θ is the relative rotation angle of the two joints. Both ignore the sign of
q (q and −q are one rotation) and bound each other: D_paper ≤ D_chordal ≤ 2·D_paper.
"""
from __future__ import annotations

import numpy as np

from ..errors import ParameterError

METRICS = ("paper", "chordal")
#: Width of the per-joint chordal embedding.
EMBEDDING_WIDTH = 10

# e(q) components as index pairs (a, b) -> factor·q_a·q_b, in the documented order
_PAIRS = ((0, 0), (1, 1), (2, 2), (3, 3), (0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3))
_FACTORS = np.array([1.0] * 4 + [np.sqrt(2.0)] * 6)
# the mirror (w, x, y, z) -> (w, x, −y, −z) flips the sign of products with one of y, z
_MIRROR_SIGNS = np.array([1.0 if ((a in (2, 3)) == (b in (2, 3))) else -1.0 for a, b in _PAIRS])


def check_metric(metric: str) -> str:
    if metric not in METRICS:
        raise ParameterError(f"unknown metric {metric!r}; choose one of {', '.join(METRICS)}")
    return metric


def check_states(q, what: str = "states") -> np.ndarray:
    """Validate a state array: (N, J, 4), finite, N ≥ 1, J ≥ 1. Returns it as an array."""
    q = np.asarray(q)
    if q.ndim != 3 or q.shape[2] != 4 or q.shape[0] < 1 or q.shape[1] < 1:
        raise ParameterError(f"{what} must have shape (frames, joints, 4), got {q.shape}")
    if not np.issubdtype(q.dtype, np.floating):
        q = q.astype(np.float64)
    if not np.all(np.isfinite(q)):
        raise ParameterError(f"{what} hold NaN or infinite values")
    return q


def check_pair(qa, qb=None) -> tuple[np.ndarray, np.ndarray]:
    """Validate A and B (B defaults to A); they must have the same joint count."""
    qa = check_states(qa, "states A")
    qb = qa if qb is None else check_states(qb, "states B")
    if qa.shape[1] != qb.shape[1]:
        raise ParameterError(f"the two state sequences have different joint counts "
                             f"({qa.shape[1]} and {qb.shape[1]})")
    return qa, qb


def normalized_weights(weights, n_joints: int) -> np.ndarray:
    """Per-joint weights as float64 (J,) summing to 1; None means equal weights.

    Raises ParameterError for the wrong length, a negative or non-finite weight,
    or weights that sum to zero.
    """
    if weights is None:
        return np.full(n_joints, 1.0 / n_joints)
    w = np.asarray(weights, dtype=np.float64)
    if w.ndim != 1 or w.shape[0] != n_joints:
        raise ParameterError(f"weights must be one number per joint ({n_joints}), "
                             f"got shape {w.shape}")
    if not np.all(np.isfinite(w)):
        raise ParameterError("weights must be finite numbers")
    if np.any(w < 0):
        bad = int(np.flatnonzero(w < 0)[0])
        raise ParameterError(f"weights must not be negative (joint {bad} has {w[bad]:g})")
    total = w.sum()
    if total <= 0:
        raise ParameterError("weights sum to zero; at least one joint needs a positive weight")
    return w / total


def check_twins(twins, n_joints: int | None = None) -> np.ndarray:
    """A mirror permutation (J,): joint j of the mirror image takes joint twins[j]'s
    rotation (``bmsdb.kinematics.mirror_permutation``). Must be an involution."""
    t = np.asarray(twins)
    n_joints = t.shape[0] if (n_joints is None and t.ndim == 1) else n_joints
    if t.shape != (n_joints,) or not np.issubdtype(t.dtype, np.integer):
        raise ParameterError(f"the mirror permutation must be one joint index per joint "
                             f"({n_joints}), got shape {t.shape} of {t.dtype}")
    t = t.astype(np.intp)
    if t.min() < 0 or t.max() >= n_joints or not np.array_equal(t[t], np.arange(n_joints)):
        raise ParameterError("the mirror permutation must pair joints with their twins "
                             "(an involution of the joint indices)")
    return t


def frame_distances(qa, qb, *, metric: str = "paper", weights=None) -> np.ndarray:
    """Whole-body distance of aligned frames: D(qa[t], qb[t]). (N, J, 4)×2 -> (N,)."""
    check_metric(metric)
    qa, qb = np.asarray(qa, dtype=np.float64), np.asarray(qb, dtype=np.float64)
    if qa.shape != qb.shape:
        raise ParameterError(f"frame_distances needs equal shapes, got {qa.shape} and {qb.shape}")
    w = normalized_weights(weights, qa.shape[1])
    dots = np.einsum("njc,njc->nj", qa, qb)
    per_joint = np.abs(dots) if metric == "paper" else dots * dots
    return np.clip(1.0 - per_joint @ w, 0.0, 1.0)


# ---- the chordal embedding ----------------------------------------------------

def embed(q, weights=None, *, dtype=np.float64) -> np.ndarray:
    """Chordal embedding: (N, J, 4) -> (N, 10·J), joint-major.

    Per joint ``e(q) = (q0², q1², q2², q3², √2q0q1, √2q0q2, √2q0q3, √2q1q2, √2q1q3,
    √2q2q3)·√(wⱼ/Σw)``, so ``embed(a)·embed(b) = Σ wⱼ(qa·qb)²/Σw = 1 − D_chordal``:
    the chordal Z is one matrix product, and inner-product search over it is exact.
    ``e(−q) = e(q)``.
    """
    q = check_states(q)
    n, j, _ = q.shape
    w = normalized_weights(weights, j)
    dtype = np.dtype(dtype)
    q = q.astype(dtype, copy=False)  # float32 out is computed in float32: no wide temporary
    out = np.empty((n, j, EMBEDDING_WIDTH), dtype=dtype)
    for c, (a, b) in enumerate(_PAIRS):
        np.multiply(q[..., a], q[..., b], out=out[..., c])
    out *= _FACTORS.astype(dtype)
    out *= np.sqrt(w).astype(dtype)[:, None]
    return out.reshape(n, j * EMBEDDING_WIDTH)


def mirror_embedding_permutation(twins, weights=None) -> tuple[np.ndarray, np.ndarray]:
    """The mirror as a signed permutation of the embedding: (index, sign), each (10·J,),
    with ``embed(mirror_states(q, twins), w) == sign * embed(q, w)[..., index]``.

    Exact when paired joints have equal weights (raises ParameterError otherwise,
    since the mirror of a weighted embedding is then not a permutation of it).
    """
    t = check_twins(twins)
    n = t.shape[0]
    if weights is not None:
        w = normalized_weights(weights, n)
        if not np.allclose(w, w[t], rtol=1e-12, atol=0.0):
            raise ParameterError("the mirror is a permutation of the embedding only when "
                                 "each joint and its twin have equal weights")
    index = (t[:, None] * EMBEDDING_WIDTH + np.arange(EMBEDDING_WIDTH)).ravel()
    sign = np.tile(_MIRROR_SIGNS, n)
    return index, sign


def mirror_embedding(e, twins, weights=None) -> np.ndarray:
    """The embedding of the mirror image, from an embedding: (N, 10·J) -> (N, 10·J)."""
    index, sign = mirror_embedding_permutation(twins, weights)
    e = np.asarray(e)
    return e[..., index] * sign.astype(e.dtype, copy=False)


# ---- the equivalent angle -------------------------------------------------------

def equivalent_angle(distance, metric: str = "paper"):
    """The angle (degrees) one joint would have to turn for this distance:
    paper ``θ = 2·arccos(1 − D)``, chordal ``θ = 2·arcsin(√D)``. Readable thresholds
    and legends: Z = 0.99 (paper) is θ ≈ 16.2°. D is clipped to [0, 1]."""
    check_metric(metric)
    d = np.clip(np.asarray(distance, dtype=np.float64), 0.0, 1.0)
    half = np.arccos(1.0 - d) if metric == "paper" else np.arcsin(np.sqrt(d))
    return np.degrees(2.0 * half)


def distance_from_angle(theta_deg, metric: str = "paper"):
    """Inverse of :func:`equivalent_angle`: paper ``1 − cos(θ/2)``, chordal ``sin²(θ/2)``.
    θ is clipped to [0°, 180°]."""
    check_metric(metric)
    half = np.radians(np.clip(np.asarray(theta_deg, dtype=np.float64), 0.0, 180.0)) / 2.0
    return 1.0 - np.cos(half) if metric == "paper" else np.sin(half) ** 2
