"""Bilateral motion spectra (DESIGN.md §3; paper §2.4–4.3).

For a state sequence Ψ (N frames, J joints, unit quaternions):

* ``Z_ij = 1 − D(Ψᵢ, Ψⱼ)``, the similarity matrix, and ``Z*_ij = 1 − D(Ψᵢ, Ψ*ⱼ)``,
  the anti-similarity matrix (Ψ* the mirror image); for two clips the
  cross-spectra ``Z_AB`` and ``Z*_AB`` (A against the mirror image of B).
* D the weighted mean joint distance, metric ``paper`` (1 − |q·p|, default) or
  ``chordal`` (1 − (q·p)², one matrix product of :func:`embed`).
* Long clips: :func:`spectrum_tiles` and tile-wise reductions
  (:func:`block_means`, :func:`block_mean_spectra`, :func:`lag_profiles`) never
  hold an N×N array.

Modules: :mod:`.metrics` (metrics, weights, embedding, equivalent angle),
:mod:`.matrices` (Z, Z*, tiles, reductions, lag profiles), :mod:`.gait`
(rapidity, stillness, stride), :mod:`.clips` (the same from clips).
Everything here is arrays in, arrays out; nothing prints.
"""
from .clips import (MAX_DIRECT_VALUES, ClipSpectra, ClipStates, clip_gait, clip_rapidity,
                    clip_spectra, clip_states, clip_stillness, resolve_weights)
from .gait import (STILL_DEG_PER_S, STILL_MIN_S, STILL_SMOOTHING_S, GaitCycle, gait_cycle,
                   rapidity, stillness_intervals, stride_period, strongest_band)
from .matrices import (DEFAULT_TILE, LagProfiles, SpectrumTile, anti_similarity,
                       bilateral_spectra, block_counts, block_mean_spectra, block_means,
                       lag_profile, lag_profiles, similarity, spectrum_tiles)
from .metrics import (EMBEDDING_WIDTH, METRICS, distance_from_angle, embed,
                      equivalent_angle, frame_distances, mirror_embedding,
                      mirror_embedding_permutation, normalized_weights)


def angle_degrees(spectrum, metric: str = "paper"):
    """A spectrum's values as equivalent angles in degrees, ``θ(1 − Z)``:
    0° identical, larger is less alike. Same shape as the input."""
    return equivalent_angle(1.0 - spectrum, metric)


__all__ = [
    "METRICS", "EMBEDDING_WIDTH", "DEFAULT_TILE", "MAX_DIRECT_VALUES",
    "STILL_DEG_PER_S", "STILL_MIN_S", "STILL_SMOOTHING_S",
    "similarity", "anti_similarity", "bilateral_spectra", "embed", "mirror_embedding",
    "mirror_embedding_permutation", "normalized_weights", "frame_distances",
    "equivalent_angle", "distance_from_angle", "angle_degrees",
    "SpectrumTile", "spectrum_tiles", "block_means", "block_mean_spectra", "block_counts",
    "LagProfiles", "lag_profile", "lag_profiles",
    "rapidity", "stillness_intervals", "stride_period", "strongest_band",
    "GaitCycle", "gait_cycle",
    "ClipStates", "ClipSpectra", "clip_states", "clip_spectra", "clip_rapidity", "clip_gait",
    "clip_stillness",
    "resolve_weights",
]
