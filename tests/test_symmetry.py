"""Symmetry of a gait per body part (bmsdb.symmetry, issue 17) on the real walks,
on walks made asymmetric at the channel level (dose-response), on clips with no
gait, against a slow reference, and beside the classic gait-lab indices.

Tolerances, stated: on every real walk here the legs' symmetry is at least
LEGS_HEALTHY and their band at 0.5 ± PHASE_TOLERANCE of the stride; a part the
change does not touch moves by at most UNTOUCHED."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import bmsdb
from bmsdb.kinematics import mirror_permutation, mirror_states
from bmsdb.symmetry import (PARTS, block_lag_sums, bootstrap_counts, clip_symmetry,
                            phase_coordination, robinson_index, step_times)
from conftest import FIXTURES, ROOT

SHARED = Path(os.environ.get("BMSDB_SHARED", ROOT.parent / "shared")) / "mocap"
CMU, BANDAI = SHARED / "cmu", SHARED / "bvh" / "bandai"
CMU_WALKS = ["02_01", "02_02", "05_01", "07_01", "07_02", "07_04", "07_05"]
BANDAI_WALKS = ["walk_normal_001", "walk_happy_001", "walk_tired_002", "walk-back_giant_001"]
LEGS_HEALTHY = 0.6
PHASE_TOLERANCE = 0.02
UNTOUCHED = 0.02
#: the walks the dose-response runs on (two CMU subjects, two Bandai styles)
DOSE_WALKS = [("cmu", "02_01"), ("cmu", "07_01"), ("bandai", "walk_normal_001"),
              ("bandai", "walk_happy_001")]


def shared(path: Path) -> Path:
    if not path.exists():
        pytest.skip(f"shared mocap file {path} is absent")
    return path


def real_walk(kind: str, name: str):
    path = CMU / f"{name}.amc" if kind == "cmu" else BANDAI / f"dataset-1_{name}.bvh"
    return bmsdb.read_clip(shared(path))


def parts_of(result) -> dict[str, dict]:
    return {p["part"]: p for p in result.to_dict()["parts"]}


# ---- changes at the channel level ---------------------------------------------------

def rotation_columns(clip, role: str) -> list[int]:
    joint = clip.skeleton.roles[role]
    start = clip.motion.columns()[joint].start
    return [start + k for k, d in enumerate(dict(clip.motion.layout)[joint]) if d.startswith("r")]


def changed(clip, values):
    return clip._with_values(values, clip.name + "~changed")


def scale_knee(clip, side: str, factor: float):
    """One knee's flexion scaled: the ``ltibia`` rx column (AMC) or the knee's
    rotation channels (BVH)."""
    values = clip.motion.values.copy()
    columns = rotation_columns(clip, f"{side}_knee")
    if clip.source_format == "asf":
        joint = clip.skeleton.roles[f"{side}_knee"]
        columns = [clip.motion.columns()[joint].start + dict(clip.motion.layout)[joint].index("rx")]
    values[:, columns] *= factor
    return changed(clip, values)


def delay_leg(clip, side: str, frames: int):
    """One leg's channels (hip, knee, ankle, toes) ``frames`` late; the first
    ``frames`` frames, which have no past, are cut."""
    values = clip.motion.values.copy()
    columns = sum((rotation_columns(clip, f"{side}_{r}") for r in ("hip", "knee", "ankle", "toes")
                   if f"{side}_{r}" in clip.skeleton.roles), [])
    values[frames:, columns] = clip.motion.values[:-frames, columns]
    return changed(clip, values[frames:])


def hold_arm(clip, side: str):
    """One arm held still at its median pose (every rotation channel of the arm)."""
    values = clip.motion.values.copy()
    columns = sum((rotation_columns(clip, f"{side}_{r}")
                   for r in ("clavicle", "shoulder", "elbow", "wrist", "hand", "fingers", "thumb")
                   if f"{side}_{r}" in clip.skeleton.roles), [])
    values[:, columns] = np.median(values[:, columns], axis=0)
    return changed(clip, values)


# ---- the real walks -----------------------------------------------------------------

@pytest.mark.parametrize("kind,name", [("cmu", n) for n in CMU_WALKS]
                         + [("bandai", n) for n in BANDAI_WALKS])
def test_real_walks_have_symmetric_legs_with_the_band_at_half_the_stride(kind, name):
    result = clip_symmetry(real_walk(kind, name))
    doc = result.to_dict()
    assert doc["gait"] is True, doc.get("reason")
    assert 0.9 <= doc["stride_s"] <= 1.6 and doc["cycles"] >= 2
    assert 0 <= doc["stride_sd_s"] < 0.1 * doc["stride_s"]
    parts = parts_of(result)
    assert set(parts) == set(PARTS)
    legs = parts["legs"]
    assert legs["symmetry"] >= LEGS_HEALTHY, legs
    for part in ("legs", "hips", "knees"):
        assert abs(parts[part]["phase"] - 0.5) <= PHASE_TOLERANCE, parts[part]
    for p in parts.values():
        lo, hi = p["ci"]
        assert 0 <= lo <= p["symmetry"] <= hi <= 1
        assert 0 <= p["strength"] <= 1
    # the legs are never the affected part of a real walk here
    assert doc["affected"] is None or doc["affected"]["part"] == "arms"
    assert set(doc) == {"gait", "stride_s", "stride_sd_s", "cycles", "parts", "affected",
                        "classic"}
    assert all(set(p) == {"part", "symmetry", "strength", "phase", "ci"} for p in doc["parts"])
    json.dumps(doc)  # plain data


def test_the_same_walk_reads_the_same_on_two_rigs():
    amc = clip_symmetry(real_walk("cmu", "02_01"))
    bvh = clip_symmetry(bmsdb.read_clip(shared(SHARED / "bvh" / "iclone" / "002_01.bvh")))
    assert abs(amc.stride_s - bvh.stride_s) < 0.01 * amc.stride_s
    a, b = parts_of(amc), parts_of(bvh)
    for part in ("legs", "hips", "knees", "arms"):
        assert abs(a[part]["symmetry"] - b[part]["symmetry"]) < 0.04, part
        assert abs(a[part]["phase"] - b[part]["phase"]) < 0.01, part


@pytest.mark.parametrize("path", [CMU / "05_11.amc",
                                  BANDAI / "dataset-1_dance-short_normal_001.bvh",
                                  BANDAI / "dataset-1_bow_normal_001.bvh",
                                  FIXTURES / "60_10.amc"])
def test_no_gait_says_so_and_gives_no_numbers(path):
    doc = clip_symmetry(bmsdb.read_clip(shared(path))).to_dict()
    assert doc["gait"] is False and doc["reason"]
    assert doc["parts"] == [] and doc["affected"] is None and doc["classic"] is None
    assert doc["stride_s"] is None and doc["cycles"] == 0


# ---- dose-response --------------------------------------------------------------------

@pytest.mark.parametrize("kind,name", DOSE_WALKS)
def test_one_knee_scaled_lowers_the_knees_index_with_the_dose(kind, name):
    clip = real_walk(kind, name)
    results = [clip_symmetry(clip if f == 1.0 else scale_knee(clip, "left", f))
               for f in (1.0, 0.9, 0.8, 0.7)]
    parts = [parts_of(r) for r in results]
    knees = [p["knees"]["symmetry"] for p in parts]
    assert all(a > b for a, b in zip(knees, knees[1:])), knees
    assert knees[0] - knees[-1] > 0.2, knees
    for untouched in ("hips", "arms", "spine"):
        values = [p[untouched]["symmetry"] for p in parts]
        assert max(values) - min(values) <= UNTOUCHED, (untouched, values)
    assert results[-1].affected == {"side": "left", "part": "knees"}
    assert all(r.affected in (None, {"side": "left", "part": "knees"}) for r in results[1:])
    # the classic view: Robinson's index on the knee's range grows with the dose too
    # (positive: the right knee moves more), nearly linearly
    si = [r.classic["rom"]["knee"]["si"] for r in results]
    assert all(a < b for a, b in zip(si, si[1:])) and si[-1] > 25, si


def test_the_right_knee_scaled_is_named_right():
    result = clip_symmetry(scale_knee(real_walk("cmu", "02_01"), "right", 0.7))
    assert result.affected == {"side": "right", "part": "knees"}
    assert result.classic["rom"]["knee"]["si"] < -25


@pytest.mark.parametrize("kind,name", DOSE_WALKS)
def test_one_leg_delayed_moves_the_band_and_lowers_the_legs_index(kind, name):
    clip = real_walk(kind, name)
    base = clip_symmetry(clip)
    stride = base.stride * base.step
    doses = (0.03, 0.06)
    results = [base] + [clip_symmetry(delay_leg(clip, "left", int(round(d * stride))))
                        for d in doses]
    parts = [parts_of(r) for r in results]
    legs = [p["legs"]["symmetry"] for p in parts]
    assert all(a > b for a, b in zip(legs, legs[1:])), legs
    for d, p in zip(doses, parts[1:]):   # the band moves by the delay: the left is late
        assert abs(p["legs"]["phase"] - (parts[0]["legs"]["phase"] - d)) < 0.012, p["legs"]
    values = [p["arms"]["symmetry"] for p in parts]
    assert max(values) - min(values) <= UNTOUCHED, values
    assert results[-1].affected == {"side": "left", "part": "legs"}
    # the classic view: the ranges of motion do not see a delay; the step times do
    knee_si = [r.classic["rom"]["knee"]["si"] for r in results]
    assert max(knee_si) - min(knee_si) < 2.0, knee_si
    steps = [r.classic["step_time_si"] for r in results]
    assert abs(steps[-1]) > abs(steps[0]) + 5, steps


@pytest.mark.parametrize("kind,name", DOSE_WALKS)
@pytest.mark.parametrize("side", ["left", "right"])
def test_one_arm_held_still_is_named(kind, name, side):
    clip = real_walk(kind, name)
    before, after = parts_of(clip_symmetry(clip)), clip_symmetry(hold_arm(clip, side))
    now = parts_of(after)
    assert before["arms"]["symmetry"] > 0.4 and now["arms"]["symmetry"] < 0.15
    for untouched in ("legs", "hips", "knees"):
        assert abs(now[untouched]["symmetry"] - before[untouched]["symmetry"]) <= UNTOUCHED
    assert after.affected == {"side": side, "part": "arms"}
    si = after.classic["rom"]["shoulder"]["si"]   # the still arm's range is near 0
    assert (si > 60) if side == "left" else (si < -60), si


# ---- against slow references ----------------------------------------------------------

def naive_profiles(q, qm, slots, source, max_lag):
    """z(k), m(k) by explicit loops: the mean over frames i < N − max_lag of the
    mean over the part's joints of |q(i)·q(i+k)|, and over its left and central
    joints of |q(i)·q*(i+k)|."""
    n = q.shape[0] - max_lag
    z, m = np.zeros(max_lag + 1), np.zeros(max_lag + 1)
    for k in range(max_lag + 1):
        for i in range(n):
            z[k] += sum(abs(float(np.dot(q[i, j], q[i + k, j]))) for j in slots) / len(slots)
            m[k] += sum(abs(float(np.dot(q[i, j], qm[i + k, j]))) for j in source) / len(source)
    return z / n, m / n


def test_block_sums_match_the_loops(walk):
    clip = walk[:160]
    sk = clip.skeleton
    roles = [r for r in PARTS["legs"] if r in sk.roles]
    names = [sk.roles[r] for r in roles]
    q, _ = clip.states(names)
    qm = mirror_states(q, mirror_permutation(sk, names))
    slots = list(range(len(names)))
    source = [k for k, r in enumerate(roles) if not r.startswith("right_")]
    max_lag = 40
    z_ref, m_ref = naive_profiles(q, qm, slots, source, max_lag)
    zsums, per_block = block_lag_sums(q, q, max_lag, 17, [slots])
    msums, _ = block_lag_sums(q, qm, max_lag, 17, [source])
    assert np.allclose(zsums[0].sum(axis=0) / per_block.sum(), z_ref, atol=1e-12)
    assert np.allclose(msums[0].sum(axis=0) / per_block.sum(), m_ref, atol=1e-12)
    assert per_block.sum() == clip.frames - max_lag
    counts = bootstrap_counts(per_block.size, 50)
    assert np.all(counts[0] == 1) and np.all(counts[1:].sum(axis=1) == per_block.size)


def test_classic_indices_by_hand():
    assert robinson_index(50.0, 50.0) == 0.0
    assert robinson_index(40.0, 60.0) == pytest.approx(40.0)   # 100·20/50
    assert robinson_index(0.0, 0.0) is None
    left = np.array([0.0, 1.0, 2.0, 3.0])
    right = np.array([0.5, 1.6, 2.4])
    pci = phase_coordination(left, right)
    phi = np.array([180.0, 216.0, 144.0])
    absolute = np.mean(np.abs(phi - 180))
    cv = 100 * np.std(phi, ddof=1) / np.mean(phi)
    assert pci["pci"] == pytest.approx(cv + 100 * absolute / 180)
    assert pci["strides"] == 3
    assert phase_coordination(left[:2], right[:1]) is None
    steps = step_times(left, right)
    assert steps["left"] == pytest.approx(np.mean([0.5, 0.4, 0.6]))
    assert steps["right"] == pytest.approx(np.mean([0.5, 0.6, 0.4]))


# ---- from the outside ---------------------------------------------------------------------

def run(*args, env=None):
    return subprocess.run([sys.executable, "-m", "bmsdb_cli", *map(str, args)],
                          capture_output=True, text=True, env=env)


def test_cli_json_html_and_parts(tmp_path):
    report = tmp_path / "r.html"
    done = run("symmetry", FIXTURES / "07_01.amc", "--json", "--parts", "legs,knees",
               "--html", report)
    assert done.returncode == 0, done.stderr
    doc = json.loads(done.stdout)
    assert doc["gait"] and [p["part"] for p in doc["parts"]] == ["legs", "knees"]
    text = report.read_text()
    assert "data:image/png;base64," in text and "<svg" in text and "http" not in \
        text.replace("http://www.w3.org/2000/svg", "")
    table = run("symmetry", FIXTURES / "05_11.amc")
    assert table.returncode == 0 and "No gait" in table.stdout
    bad = run("symmetry", FIXTURES / "07_01.amc", "--parts", "tail")
    assert bad.returncode != 0 and "unknown part" in bad.stderr and "Traceback" not in bad.stderr


def test_archive_stores_figures_of_walks_only(tmp_path):
    from bmsdb.archive import Archive
    from bmsdb.store.symmetry_rows import stored_symmetry
    store = tmp_path / "archive"
    with Archive.init(store) as archive:
        assert archive.ingest([FIXTURES / "07_01.amc", FIXTURES / "05_11.amc",
                               FIXTURES / "60_10.amc"]).ok
        with archive.catalogue.session() as s:
            figures = stored_symmetry(s)
        assert set(figures) == {"07_01"}
        assert figures["07_01"] == clip_symmetry(archive.load_clip("07_01")).to_dict()
    env = dict(os.environ, BMSDB_STORE=str(store))
    listed = run("ls", "--sort", "symmetry", "--json", env=env)
    assert listed.returncode == 0, listed.stderr
    rows = json.loads(listed.stdout)
    assert [r["name"] for r in rows] == ["07_01"] and rows[0]["symmetry"] > LEGS_HEALTHY
    table = run("symmetry", "--archive", env=env)
    assert table.returncode == 0 and "07_01" in table.stdout and "05_11" not in table.stdout
    from bmsdb.web.service import BrowserService
    with Archive.open(store) as archive:
        service = BrowserService(archive)
        assert service.describe("07_01")["symmetry"]["gait"] is True
        assert service.describe("05_11")["symmetry"] is None
