"""Shared fixtures: paths to the bundled real clips and to the shared CMU folder."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FIXTURES = ROOT / "fixtures" / "cmu"
SHARED_CMU = Path(os.environ.get("BMSDB_SHARED_CMU", ROOT.parent / "shared" / "mocap" / "cmu"))
#: The joint sets of CMU skeletons by bone name, as bmsdb had them before joint
#: sets were defined by role (what the roles must give back on CMU).
CMU_JOINT_SETS = {
    "paper": ("root", "lowerback", "upperback", "thorax", "lowerneck", "upperneck",
              "head", "lfemur", "rfemur", "ltibia", "rtibia", "lhumerus", "rhumerus",
              "lradius", "rradius"),
    "spine": ("lowerback", "upperback", "thorax", "lowerneck", "upperneck", "head"),
    "legs": ("lfemur", "ltibia", "lfoot", "ltoes", "rfemur", "rtibia", "rfoot", "rtoes"),
    "arms": ("lclavicle", "lhumerus", "lradius", "lwrist", "lhand", "lfingers", "lthumb",
             "rclavicle", "rhumerus", "rradius", "rwrist", "rhand", "rfingers", "rthumb"),
}
LEVEL_WALKS = ("02_01", "02_02", "05_01", "07_01", "07_02", "07_04", "07_05")


def shared_amc_files() -> list[Path]:
    return sorted(SHARED_CMU.glob("*.amc")) if SHARED_CMU.is_dir() else []


@pytest.fixture
def fixtures_dir() -> Path:
    return FIXTURES


@pytest.fixture
def shared_cmu() -> Path:
    if not SHARED_CMU.is_dir():
        pytest.skip(f"shared CMU folder {SHARED_CMU} is absent")
    return SHARED_CMU


@pytest.fixture(scope="session")
def walk():
    import bmsdb
    return bmsdb.read_clip(FIXTURES / "07_01.amc")


@pytest.fixture(scope="session")
def run_clip():
    import bmsdb
    return bmsdb.read_clip(FIXTURES / "09_06.amc")


@pytest.fixture(scope="session")
def dance():
    import bmsdb
    return bmsdb.read_clip(FIXTURES / "05_11.amc")
