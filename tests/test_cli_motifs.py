"""``bmsdb motifs`` from the outside."""
from __future__ import annotations

import json
import subprocess
import sys

from conftest import FIXTURES


def run(*args):
    return subprocess.run([sys.executable, "-m", "bmsdb_cli", *map(str, args)],
                          capture_output=True, text=True)


def test_motifs_json_and_table_on_the_walk():
    done = run("motifs", FIXTURES / "07_01.amc", "--json")
    assert done.returncode == 0, done.stderr
    doc = json.loads(done.stdout)
    assert doc["clip"] == "07_01" and doc["fps"] == 120 and doc["frames"] == 316
    assert doc["segments"][0]["start"] == 0 and doc["segments"][-1]["end"] == 316
    motifs = {m["motif"] for m in doc["motifs"]}
    assert "anti_phase" in motifs
    table = run("motifs", FIXTURES / "07_01.amc")
    assert table.returncode == 0 and "anti_phase" in table.stdout and "period_s" in table.stdout


def test_motifs_bad_clip_exits_non_zero(tmp_path):
    bad = tmp_path / "07_02.amc"
    bad.write_text(":FULLY-SPECIFIED\n:DEGREES\n1\nroot 1 2 3\n")
    (tmp_path / "07.asf").write_bytes((FIXTURES / "07.asf").read_bytes())
    done = run("motifs", bad)
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert f"{bad}:4:" in done.stderr
