"""Segmentation on takes of one activity (shared CMU walks): no boundary where
nothing changes, and the fast code equals its slow reference where the
contrast floor is what decides."""
from __future__ import annotations

from dataclasses import asdict

import numpy as np
import pytest

import bmsdb
from bmsdb.motifs import analysis_frames
from bmsdb.segmentation import SegmentParams, segment
from bmsdb.spectra import equivalent_angle, similarity
from conftest import SHARED_CMU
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
