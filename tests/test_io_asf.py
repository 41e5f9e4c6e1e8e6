"""The ASF reader on real skeletons and on damaged ones."""
from __future__ import annotations

import numpy as np
import pytest

import bmsdb
from bmsdb.errors import AsfError
from bmsdb.io.asf import parse_asf
from conftest import FIXTURES
from plain_reader import plain_read_asf


@pytest.fixture(scope="module")
def asf_text():
    return (FIXTURES / "07.asf").read_text()


def test_reads_units_root_bones_limits_and_hierarchy():
    sk = bmsdb.read_asf(FIXTURES / "07.asf")
    assert sk.source.length_unit == 0.45 and sk.source.angle_unit == "deg" and sk.source.mass_unit == 1.0
    assert sk.source.root_order == ("tx", "ty", "tz", "rx", "ry", "rz") and sk.source.root_axis == "xyz"
    assert len(sk.source.bones) == 30 and sk.names[0] == "root" and len(sk.names) == 31
    femur = sk.source.bone("lfemur")
    assert femur.dof == ("rx", "ry", "rz") and femur.axis == (0.0, 0.0, 20.0)
    assert femur.limits == ((-160.0, 20.0), (-70.0, 70.0), (-60.0, 70.0))
    assert sk.source.parent_of["ltibia"] == "lfemur" and sk.source.parent_of["lhipjoint"] == "root"
    # parents come before children
    assert all(sk.parents[k] < k for k in range(1, len(sk.names)))
    assert sk.metres_per_unit == pytest.approx(0.0254 / 0.45)


def test_shared_skeletons_match_the_plain_reader(shared_cmu):
    for asf in sorted(shared_cmu.glob("*.asf")):
        sk = bmsdb.read_asf(asf)
        bones, parent, unit = plain_read_asf(asf)
        assert set(bones) == {b.name for b in sk.source.bones} and unit == sk.source.length_unit
        for name, b in bones.items():
            ours = sk.source.bone(name)
            np.testing.assert_allclose(ours.direction, b["direction"], atol=1e-15)
            assert ours.length == b["length"] and list(ours.dof) == b["dof"]
            assert sk.source.parent_of[name] == parent[name]


def test_radian_skeletons_are_kept_in_degrees(asf_text):
    text = asf_text.replace("angle deg", "angle rad").replace("axis 0 0 20  XYZ", "axis 0 0 0.5  XYZ")
    sk = parse_asf(text)
    assert sk.source.angle_unit == "rad"
    assert sk.source.bone("lfemur").axis[2] == pytest.approx(np.degrees(0.5))


BAD_ASF = {
    "empty": (lambda t: "", "empty file"),
    "no hierarchy": (lambda t: t[: t.index(":hierarchy")], "no :hierarchy"),
    "unknown bone in hierarchy": (lambda t: t.replace("lfemur ltibia", "lfemur ltibia lnose"),
                                  "'lnose', which :bonedata lacks"),
    "bad number": (lambda t: t.replace("length 6.92462", "length six", 1), "not a number"),
    "nan direction": (lambda t: t.replace("direction 0.34202 -0.939693 0", "direction nan 1 0", 1),
                      "not a finite number"),
    "too few axis values": (lambda t: t.replace("axis 0 0 20  XYZ", "axis 0 20  XYZ", 1),
                            "three angles"),
    "limits for dofs": (lambda t: t.replace("           (-60.0 70.0)\n", "", 1),
                        "2 limits for 3 dofs"),
    "unclosed block": (lambda t: t.replace("  end\n  begin\n     id 2", "  begin\n     id 2", 1),
                       "'begin' inside a bone block"),
    "bad dof": (lambda t: t.replace("dof rx ry rz", "dof rx rq rz", 1), "bad dof list"),
    "cycle": (lambda t: t.replace("    lfemur ltibia\n", "    lfemur ltibia\n    ltoes lfemur\n"),
              "two parents"),
}


@pytest.mark.parametrize("case", list(BAD_ASF))
def test_bad_asf_names_file_and_line(case, asf_text, tmp_path):
    damage, message = BAD_ASF[case]
    path = tmp_path / "07.asf"
    path.write_text(damage(asf_text))
    with pytest.raises(AsfError) as info:
        bmsdb.read_asf(path)
    assert message in str(info.value)
    assert info.value.file == str(path) and info.value.line >= 1


def test_binary_asf(tmp_path):
    path = tmp_path / "x.asf"
    path.write_bytes(b"# hi\n:version 1.10\n\x00\x01\x02junk")
    with pytest.raises(AsfError, match="binary data") as info:
        bmsdb.read_asf(path)
    assert info.value.line == 3
