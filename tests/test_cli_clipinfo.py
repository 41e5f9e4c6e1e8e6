"""``bmsdb info`` and ``bmsdb mirror`` from the outside: output, exit codes, errors."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np

import bmsdb
from conftest import FIXTURES


def run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "bmsdb_cli", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd)


def test_info_json_on_a_real_clip():
    done = run("info", FIXTURES / "05_11.amc", "--json")
    assert done.returncode == 0, done.stderr
    info = json.loads(done.stdout)
    assert info["clip"] == "05_11" and info["frames"] == 591 and info["fps"] == 120
    assert info["duration_s"] == round(591 / 120, 6)
    assert 1.4 < info["height_m"] < 2.0 and len(info["bones"]) == 31
    assert "lfemur" in info["joints"]
    text = run("info", FIXTURES / "05_11.amc", "--fps", "60")
    assert "duration_s  9.85" in text.stdout


def test_mirror_writes_an_amc_that_reads_back_as_the_mirror(tmp_path):
    out = tmp_path / "mirror.amc"
    done = run("mirror", FIXTURES / "07_01.amc", "-o", out)
    assert done.returncode == 0, done.stderr
    clip = bmsdb.read_clip(FIXTURES / "07_01.amc")
    back = bmsdb.read_clip(out, asf=FIXTURES / "07.asf")
    np.testing.assert_array_equal(back.motion.values, clip.mirrored().motion.values)


def test_bad_input_exits_non_zero_with_one_line(tmp_path):
    bad = tmp_path / "07_01.amc"
    lines = (FIXTURES / "07_01.amc").read_text().splitlines()
    lines[10] = "lhumerus 1 2 banana"
    bad.write_text("\n".join(lines))
    (tmp_path / "07.asf").write_bytes((FIXTURES / "07.asf").read_bytes())
    done = run("info", bad)
    assert done.returncode == 2
    assert done.stderr.strip() == f"bmsdb: error: {bad}:11: bone 'lhumerus': 'banana' is not a number"
    assert "Traceback" not in done.stderr
    missing = run("info", tmp_path / "nope.amc")
    assert missing.returncode == 3 and len(missing.stderr.strip().splitlines()) == 1
    noasf = tmp_path / "sub"
    noasf.mkdir()
    (noasf / "07_01.amc").write_bytes((FIXTURES / "07_01.amc").read_bytes())
    done = run("info", noasf / "07_01.amc")
    assert done.returncode == 3 and "07.asf" in done.stderr and "--asf" in done.stderr


def test_help_explains():
    done = run("--help")
    assert done.returncode == 0 and "info" in done.stdout and "mirror" in done.stdout
    assert "mirror image" in run("mirror", "--help").stdout


def test_frame_rate_from_the_sheet_beside_the_clip(tmp_path):
    assert '"fps": 60.0' in run("info", FIXTURES / "60_10.amc", "--json").stdout
    assert '"fps": 30.0' in run("info", FIXTURES / "60_10.amc", "--fps", "30", "--json").stdout
    alone = tmp_path / "60_10.amc"          # no sheet beside it: 120
    alone.write_bytes((FIXTURES / "60_10.amc").read_bytes())
    assert '"fps": 120.0' in run("info", alone, "--asf", FIXTURES / "60.asf", "--json").stdout
