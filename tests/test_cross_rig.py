"""Clips of two rigs compared on the common footing (bmsdb.poses): the same CMU
trial as Acclaim AMC and as iClone BVH (BVH frame i is AMC frame 2i + 1)."""
from __future__ import annotations

import numpy as np
import pytest

import bmsdb
from bmsdb.clip import Clip
from bmsdb.poses import POSE_SLOTS, SLOT_TWINS, direction_states
from bmsdb.splice import clip_splice_points
from conftest import ROOT, SHARED_CMU

ICLONE = ROOT.parent / "shared" / "mocap" / "bvh" / "iclone" / "002_01.bvh"
pytestmark = pytest.mark.skipif(not (ICLONE.is_file() and (SHARED_CMU / "02_01.amc").is_file()),
                                reason="the shared iClone and CMU files are absent")


@pytest.fixture(scope="module")
def pair():
    amc = bmsdb.read_clip(SHARED_CMU / "02_01.amc")
    at_60 = Clip("02_01@60", amc.skeleton, amc.motion.with_values(amc.motion.values[1::2]), 60.0)
    bvh = bmsdb.read_clip(ICLONE)
    n = min(bvh.frames, at_60.frames)
    return bvh[:n], at_60[:n]


def _angles(a, b) -> np.ndarray:
    dots = np.clip(np.abs(np.sum(a * b, axis=-1)), 0.0, 1.0)
    return np.degrees(2 * np.arccos(dots))


def test_the_footing_agrees_across_rigs_slot_by_slot(pair):
    bvh, amc = pair
    deg = _angles(direction_states(bvh), direction_states(amc))
    assert deg.shape[1] == len(POSE_SLOTS)
    mean = dict(zip(POSE_SLOTS, deg.mean(axis=0)))
    # limbs and pelvis agree within a few degrees (measured 0.3-3.5°); the chest,
    # head and feet less (measured 8-14°): the rigs place neck, head and toe
    # joints differently, a constant offset between the two skeletons
    limbs = [s for s in POSE_SLOTS if s.endswith(("thigh", "shin", "arm")) or s == "pelvis"]
    assert max(mean[s] for s in limbs) < 4.0, mean
    assert max(mean.values()) < 16.0, mean
    # while the joints' own rotations do not compare at all across rigs
    q_bvh, _ = bvh.states("paper")
    q_amc, _ = amc.states("paper")
    assert _angles(q_bvh, q_amc).mean(axis=0).max() > 60.0


def test_the_mirror_is_the_same_rule_on_the_footing(pair):
    bvh, _ = pair
    mirrored = bvh.mirrored()
    plain, of_mirror = direction_states(bvh), direction_states(mirrored)
    rule = plain[:, SLOT_TWINS] * np.array([1.0, 1.0, -1.0, -1.0])
    assert _angles(rule, of_mirror).max() < 1e-4  # degrees; arccos near 1 limits it


def test_splice_points_between_rigs_join_the_same_instants(pair):
    bvh, amc = pair
    found = clip_splice_points(bvh, amc, threshold_deg=15.0, top=20)
    assert found, "no transition between the two rigs"
    same = [t for t in found if abs(t.from_frame - t.to_frame) <= 1]
    assert len(same) >= len(found) // 2, found[:5]
