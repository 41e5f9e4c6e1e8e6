"""Segmentation on takes of one activity (shared CMU walks): no boundary where
nothing changes, and the fast code equals its slow reference where the
contrast floor is what decides."""
from __future__ import annotations

from dataclasses import asdict

import numpy as np
import pytest

import bmsdb
from bmsdb.motifs import analysis_frames
from bmsdb.segmentation import (SegmentParams, block_similarity, foote_novelty,
                                phase_free_similarity, segment)
from bmsdb.spectra import equivalent_angle, similarity
from conftest import SHARED_CMU
import naive_novelty
import naive_segmentation


def spectrum(name):
    path = SHARED_CMU / f"{name}.amc"
    if not path.exists():
        pytest.skip(f"{path} is absent")
    clip = bmsdb.read_clip(path)
    q, _ = clip.states()
    idx = analysis_frames(clip.frames, clip.fps, 30.0)
    rate = (idx.size - 1) / ((clip.frames - 1) / clip.fps)
    return equivalent_angle(1.0 - similarity(q[idx])), rate


def test_a_long_plain_walk_is_one_segment():
    """03_03: 38 s of walking. Its novelty has peaks that stand out of the local
    statistics (they are relative: with no floor on the contrast there are cuts),
    but none separates its sides by 8° of mean angle."""
    z, rate = spectrum("03_03")
    assert segment(z, rate) == [(0, z.shape[0])]
    assert len(segment(z, rate, SegmentParams(min_contrast_deg=1e-3))) > 3


@pytest.mark.parametrize("name", ["02_02", "07_05"])
@pytest.mark.parametrize("floor", [SegmentParams().min_contrast_deg, 1e-3])
def test_segmentation_equals_its_slow_reference_on_walks(name, floor):
    """Short walks, where a peak stands out of its local statistics but not by the
    contrast floor: with the floor one segment, without it a cut, the same in both."""
    z, rate = spectrum(name)
    p = SegmentParams(min_contrast_deg=floor)
    fast = segment(z, rate, p)
    assert fast == naive_segmentation.segment(z.tolist(), rate, **asdict(p))
    assert len(fast) == (1 if floor == SegmentParams().min_contrast_deg else 2)


@pytest.mark.parametrize("m,half", [(1, 2), (3, 2), (5, 15), (37, 15), (46, 30), (46, 60),
                                    (130, 60), (200, 15), (7, 3)])
def test_compiled_novelty_gives_the_bits_of_the_numpy_form(m, half):
    """Every edge case of the kernel's cut (matrices smaller than half the kernel,
    than the kernel, and larger), on symmetric similarities with repeated values
    and a NaN cell, as the numpy form that ingest used before computed them."""
    rng = np.random.default_rng(m * 1000 + half)
    for _ in range(5):
        sim = np.round(rng.uniform(0, 1, (m, m)), 2)
        sim = (sim + sim.T) / 2
        if m > 3:
            sim[1, 2] = np.nan
        fast = foote_novelty(sim, half)
        assert fast.tobytes() == naive_novelty.foote_novelty(sim, half).tobytes()


@pytest.mark.parametrize("name", ["02_02", "07_05", "03_03"])
def test_compiled_novelty_gives_the_numpy_bits_on_real_walks(name):
    z, rate = spectrum(name)
    sim, step = block_similarity(z, rate)
    sim = phase_free_similarity(sim, int(round(SegmentParams().cycle_s * rate / step / 2)))
    for half in (15, 30, 60):
        assert foote_novelty(sim, half).tobytes() == naive_novelty.foote_novelty(sim, half).tobytes()
