"""The BVH format layer: the fast reader equals the plain one on every real file
and on rewritten variants, documents round-trip exactly, forward kinematics of
the document agrees with bvhio, and every kind of bad input gives a BvhError
naming the file and the line."""
from __future__ import annotations

import csv
import math
import os
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import bmsdb
from bmsdb.errors import BvhError, NotFoundError, ParameterError
from bmsdb.io.bvh import (CHANNEL_NAMES, BvhDocument, BvhJoint, _fast_frames, _Header,
                          _plain_frames, format_bvh, known_frame_rate, parse_bvh, read_bvh,
                          write_bvh)
from conftest import ROOT
from plain_bvh import plain_parse_bvh, plain_read_bvh, plain_world_positions

SHARED_BVH = Path(os.environ.get("BMSDB_SHARED_BVH", ROOT.parent / "shared" / "mocap" / "bvh"))
FIXTURE = ROOT / "fixtures" / "bvh" / "002_01.bvh"


def shared_bvh_files() -> list[Path]:
    return sorted(SHARED_BVH.glob("*/*.bvh")) if SHARED_BVH.is_dir() else []


def every_bvh_file() -> list:
    """The fixture, then each shared file (one skipping placeholder when absent)."""
    shared = shared_bvh_files() or [pytest.param(None, marks=pytest.mark.skip(
        reason=f"shared BVH folder {SHARED_BVH} is absent"), id="shared-absent")]
    return [FIXTURE] + shared


def _id(path) -> str:
    return "none" if path is None else f"{path.parent.name}/{path.name}"


def assert_same_document(a: BvhDocument, b: BvhDocument, lines: bool = True) -> None:
    assert a.joints == b.joints
    if lines:
        assert [j.line for j in a.joints] == [j.line for j in b.joints]
    assert a.frame_time == b.frame_time
    assert a.values.dtype == b.values.dtype == np.float64
    assert a.values.shape == b.values.shape
    assert np.array_equal(a.values, b.values)
    assert np.array_equal(np.signbit(a.values), np.signbit(b.values))   # -0.0 stays -0.0


def assert_matches_plain(doc: BvhDocument, plain: dict) -> None:
    assert [(j.name, j.parent, j.offset, j.channels, j.end_site, j.line) for j in doc.joints] == \
        [(j["name"], j["parent"], j["offset"], j["channels"], j["end_site"], j["line"])
         for j in plain["joints"]]
    assert doc.frame_time == plain["frame_time"]
    expected = np.array(plain["frames"], dtype=np.float64).reshape(doc.values.shape)
    assert np.array_equal(doc.values, expected)


# ---- real files ---------------------------------------------------------------------
@pytest.mark.parametrize("path", every_bvh_file(), ids=_id)
def test_fast_reader_equals_the_plain_reader(path):
    doc = read_bvh(path)
    assert_matches_plain(doc, plain_read_bvh(path))
    # and the library's own two paths agree
    header = _Header(path.read_bytes(), str(path))
    assert np.array_equal(_fast_frames(path.read_bytes(), header),
                          _plain_frames(path.read_bytes(), header))
    text = path.read_text()
    assert doc.hierarchy_text == text[:text.index("MOTION")]


def test_shared_files_fit_their_manifest_and_readme_facts():
    files = shared_bvh_files()
    if not files:
        pytest.skip(f"shared BVH folder {SHARED_BVH} is absent")
    with open(SHARED_BVH / "MANIFEST.tsv", newline="") as fh:
        manifest = {row["file"]: row for row in csv.DictReader(fh, delimiter="\t")}
    assert len(manifest) == len(files) == 19
    for path in files:
        row = manifest[f"{path.parent.name}/{path.name}"]
        doc = read_bvh(path)
        assert doc.frames == int(row["frames"])
        assert round(doc.fps, 4) == float(row["fps"])
        assert known_frame_rate(doc.frame_time) == (30.0 if row["rig"] == "bandai" else 60.0)
        assert doc.values.shape[1] == doc.channel_count
        if row["rig"] == "bandai":
            assert len(doc.joints) == 22 and doc.joints[0].name == "joint_Root"
            assert all(j.channels == ("Xposition", "Yposition", "Zposition", "Zrotation",
                                      "Xrotation", "Yrotation") for j in doc.joints)
            # position channels below Hips equal the OFFSET: they replace it
            for k, (joint, cols) in enumerate(zip(doc.joints, doc.channel_columns())):
                if k > 1:
                    np.testing.assert_allclose(doc.values[:, cols][:, :3],
                                               np.tile(joint.offset, (doc.frames, 1)), atol=1e-5)
            assert not doc.values[:, :6].any()               # joint_Root is zero throughout
        else:
            assert 100 <= len(doc.joints) <= 101
            assert doc.joints[0].channels == ("Xposition", "Yposition", "Zposition",
                                              "Zrotation", "Yrotation", "Xrotation")
            assert all(j.channels == ("Zrotation", "Yrotation", "Xrotation")
                       for j in doc.joints[1:])


def test_document_helpers():
    doc = read_bvh(FIXTURE)
    columns = doc.channel_columns()
    assert len(columns) == len(doc.joints) == 101
    assert columns[0] == slice(0, 6) and columns[1] == slice(6, 9)
    assert columns[-1].stop == doc.channel_count == doc.values.shape[1] == 306
    assert doc.frames == 171 and doc.fps == 1 / 0.016667
    assert doc.joints[doc.joint_index("CC_Base_Hip")].parent == 0
    assert doc.joints[0].parent == -1 and doc.joints[0].line == 2
    ends = [j for j in doc.joints if j.end_site is not None]
    assert len(ends) == 41


# ---- rewritten variants ----------------------------------------------------------------
def _fixture_text() -> str:
    return FIXTURE.read_text()


def _frame_lines_rewritten(text: str, rewrite) -> str:
    head, body = text.split("Frame Time: 0.016667\n")
    rows = [rewrite(row.split()) for row in body.splitlines() if row.strip()]
    return head + "Frame Time: 0.016667\n" + "\n".join(rows) + "\n"


VARIANTS = {
    "crlf": lambda t: t.replace("\n", "\r\n"),
    "tabs everywhere": lambda t: "\n".join("\t" + "\t\t".join(l.split(" ")) + "\t"
                                           for l in t.split("\n")),
    "trailing spaces and blank lines": lambda t: "\n\n".join(l + "  " for l in t.split("\n")),
    "bandai tabs after the colon": lambda t: t.replace("Frames: ", "Frames:\t").replace(
        "Frame Time: ", "Frame Time:\t"),
    "exponents": lambda t: _frame_lines_rewritten(
        t, lambda row: " ".join(f"{float(v):.6e}" for v in row)),
    "long mantissas and odd spellings": lambda t: _frame_lines_rewritten(
        t, lambda row: " ".join([f"{float(v):.20f}", "+" + v.lstrip("-"), f"{float(v):.17E}"][k % 3]
                                for k, v in enumerate(row))),
    "no final newline": lambda t: t.rstrip("\n"),
    "byte order mark": lambda t: "\ufeff" + t,
}


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_rewritten_variants_read_like_the_plain_reader(variant):
    text = VARIANTS[variant](_fixture_text())
    doc = parse_bvh(text.encode("utf-8"))
    assert_matches_plain(doc, plain_parse_bvh(text.lstrip("\ufeff")))
    if variant not in ("exponents", "long mantissas and odd spellings"):
        assert np.array_equal(doc.values, read_bvh(FIXTURE).values)


def test_braces_on_keyword_lines_and_names_with_spaces():
    text = ("HIERARCHY\nROOT Hips {\n OFFSET 0 1 2\n CHANNELS 3 Yposition Xrotation Zposition\n"
            " JOINT Left Up Leg\n {\n OFFSET 1 0 0\n CHANNELS 0\n End Site {\n OFFSET 0 -1 0\n"
            " }\n }\n}\nMOTION\nFrames: 2\nFrame Time: 0.04\n1 2 3\n4 5 6\n")
    doc = parse_bvh(text)
    assert [j.name for j in doc.joints] == ["Hips", "Left Up Leg"]
    assert doc.joints[0].channels == ("Yposition", "Xrotation", "Zposition")
    assert doc.joints[1].channels == () and doc.joints[1].end_site == (0.0, -1.0, 0.0)
    assert doc.values.tolist() == [[1, 2, 3], [4, 5, 6]] and doc.fps == 25.0
    assert_same_document(parse_bvh(format_bvh(doc)), doc, lines=False)


def test_a_document_without_channels_or_frames():
    text = "HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\nCHANNELS 0\n}\nMOTION\nFrames: 0\nFrame Time: 1\n"
    doc = parse_bvh(text)
    assert doc.values.shape == (0, 0) and doc.frames == 0
    assert_same_document(parse_bvh(format_bvh(doc)), doc)


# ---- round trip -------------------------------------------------------------------------
@pytest.mark.parametrize("path", every_bvh_file(), ids=_id)
def test_round_trip_of_real_files(path, tmp_path):
    doc = read_bvh(path)
    out = tmp_path / "out.bvh"
    write_bvh(out, doc)
    again = read_bvh(out)
    assert_same_document(again, doc)        # same layout: same joint lines too
    assert format_bvh(again) == out.read_text()
    rounded = parse_bvh(format_bvh(doc, precision=6))
    assert rounded.joints == doc.joints
    np.testing.assert_allclose(rounded.values, doc.values, rtol=0, atol=5.1e-7)


_name = st.text(alphabet="abcdefghijKLMNOP_0123456789:.", min_size=1, max_size=12)
_float = st.floats(allow_nan=False, allow_infinity=False, width=64)


@st.composite
def documents(draw):
    count = draw(st.integers(1, 12))
    names = draw(st.lists(_name, min_size=count, max_size=count, unique=True))
    joints, depth_first = [], [0]
    for k in range(count):
        parent = -1 if k == 0 else draw(st.sampled_from(depth_first))
        if k:   # a new joint's parent is on the current depth-first path
            depth_first = depth_first[:depth_first.index(parent) + 1]
        depth_first.append(k)
        channels = tuple(draw(st.permutations(CHANNEL_NAMES))[:draw(st.integers(0, 6))])
        end = draw(st.one_of(st.none(), st.tuples(_float, _float, _float)))
        joints.append(BvhJoint(names[k], parent, draw(st.tuples(_float, _float, _float)),
                               channels, end, line=0))
    width = sum(len(j.channels) for j in joints)
    frames = draw(st.integers(0, 5)) if width else 0
    values = np.array(draw(st.lists(_float, min_size=frames * width, max_size=frames * width)),
                      dtype=np.float64).reshape(frames, width)
    frame_time = draw(st.floats(1e-6, 10.0))
    return BvhDocument(tuple(joints), frame_time, values)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(documents(), st.sampled_from(["\n", "\r\n"]))
def test_generated_documents_round_trip_and_read_like_the_plain_reader(doc, newline):
    text = format_bvh(doc).replace("\n", newline)
    again = parse_bvh(text.encode())
    assert_same_document(again, doc, lines=False)
    assert_matches_plain(again, plain_parse_bvh(text))
    assert format_bvh(again).replace("\n", newline) == text


def test_writer_refuses_documents_it_cannot_write(tmp_path):
    doc = read_bvh(FIXTURE)
    path = tmp_path / "bad.bvh"
    broken = {
        "wrong width": BvhDocument(doc.joints, doc.frame_time, doc.values[:, 1:]),
        "nan": BvhDocument(doc.joints, doc.frame_time, np.where(doc.values == 0, np.nan, 0)),
        "zero frame time": BvhDocument(doc.joints, 0.0, doc.values),
        "twice a name": BvhDocument(doc.joints[:2] + (replace(doc.joints[2], name="RL_BoneRoot"),)
                                    + doc.joints[3:], doc.frame_time, doc.values),
        "child before parent": BvhDocument((doc.joints[1],) + doc.joints[:1] + doc.joints[2:],
                                           doc.frame_time, doc.values),
    }
    for what, bad in broken.items():
        with pytest.raises(ParameterError):
            write_bvh(path, bad)
        assert not list(tmp_path.iterdir()), what


def test_known_frame_rate():
    assert known_frame_rate(0.0333333) == 30.0
    assert known_frame_rate(0.016667) == 60.0
    assert known_frame_rate(0.00833333) == 120.0
    assert known_frame_rate(1001 / 30000) == 30000 / 1001       # NTSC stays NTSC
    assert known_frame_rate(0.0125) == 80.0                     # no known rate: 1/frame_time
    assert known_frame_rate(1 / 30.1) == pytest.approx(30.1)    # 0.33 % off 30: not snapped
    for bad in (0.0, -0.1, math.nan, math.inf):
        with pytest.raises(ParameterError):
            known_frame_rate(bad)


# ---- bad input -------------------------------------------------------------------------
def _lines() -> list[str]:
    return _fixture_text().split("\n")


def _edit(edit) -> bytes:
    lines = _lines()
    edit(lines)
    return "\n".join(lines).encode("utf-8")


def _set(k, text):
    return lambda ls: ls.__setitem__(k - 1, text)


def _frame(k):       # 1-based line of frame k (1-based)
    return 673 + k


def _values(k, extra=None, drop=0, token=None):
    def edit(ls):
        words = ls[_frame(k) - 1].split()
        if drop:
            words = words[:-drop]
        if extra:
            words.append(extra)
        if token:
            words[7] = token
        ls[_frame(k) - 1] = " ".join(words)
    return edit


BAD = {
    "empty file": (lambda ls: ls.clear(), "empty file", 1),
    "only blanks": (lambda ls: ls.__setitem__(slice(None), [" \t", "", "\r"]), "empty file", 1),
    "truncated frame": (lambda ls: ls.__setitem__(slice(-2, None), [ls[-2][:700]]),
                        "truncated: the last frame has", 844),
    "too many values": (_values(40, extra="1.0"), "frame 40 has 307 values, the channels need "
                        "306 (too many)", _frame(40)),
    "too few values": (_values(41, drop=2), "frame 41 has 304 values, the channels need 306 "
                       "(too few)", _frame(41)),
    "missing CHANNELS": (lambda ls: ls.__delitem__(8), "JOINT 'CC_Base_Hip' (line 6) has no "
                         "CHANNELS line", 9),
    "missing CHANNELS before End Site": (
        lambda ls: ls.__delitem__(ls.index(next(l for l in ls if "CC_Base_R_ToeBaseShareBone"
                                                in l)) + 3),
        "has no CHANNELS line", None),
    "CHANNELS count": (_set(5, "CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation"),
                       "CHANNELS says 6 but names 5", 5),
    "unknown channel": (_set(9, "CHANNELS 3 Zrotation Wrotation Xrotation"),
                        "unknown channel name 'Wrotation'", 9),
    "channel twice": (_set(9, "CHANNELS 3 Zrotation Xrotation Zrotation"),
                      "channel Zrotation appears twice", 9),
    "seven channels": (_set(9, "CHANNELS 7 Zrotation Xrotation Yrotation Xposition Yposition "
                            "Zposition Xposition"), "more than 6", 9),
    "nan": (_values(3, token="nan"), "frame 3, CC_Base_Hip Yrotation: 'nan' is not a finite "
            "number", _frame(3)),
    "inf": (_values(3, token="-inf"), "'-inf' is not a finite number", _frame(3)),
    "overflow": (_values(3, token="1e999"), "'1e999' is not a finite number", _frame(3)),
    "a non-number": (_values(5, token="1.2.3"), "frame 5, CC_Base_Hip Yrotation: '1.2.3' is not "
                     "a number", _frame(5)),
    "underscore digits": (_values(5, token="1_000"), "'1_000' is not a number", _frame(5)),
    "non-number OFFSET": (_set(8, "OFFSET 0.0 x 105.2"), "OFFSET: 'x' is not a number", 8),
    "more frame lines than Frames": (_set(672, "Frames: 170"), "more frame lines than "
                                     "'Frames: 170' (line 672)", _frame(171)),
    "fewer frame lines than Frames": (_set(672, "Frames: 172"), "'Frames: 172' but the file "
                                      "has 171 frame lines (the last on line 844)", 672),
    "Frames not a number": (_set(672, "Frames: many"), "'many' is not a whole number", 672),
    "Frames missing": (lambda ls: ls.__delitem__(671), "needs a 'Frames:' line", 672),
    "Frame Time missing": (lambda ls: ls.__delitem__(672), "needs a 'Frame Time:' line", 673),
    "missing MOTION": (lambda ls: ls.__setitem__(slice(670, None), []), "no MOTION section",
                       670),
    "MOTION inside braces": (lambda ls: ls.__delitem__(669), "unbalanced braces: MOTION while "
                             "ROOT 'RL_BoneRoot' of line 2 is still open", 670),
    "extra closing brace": (lambda ls: ls.insert(669, "}"), "unbalanced braces: '}' closes "
                            "nothing", 671),
    "stray opening brace": (lambda ls: ls.insert(3, "{"), "'{' opens nothing", 4),
    "no opening brace": (lambda ls: ls.__delitem__(6), "expected '{' to open JOINT "
                         "'CC_Base_Hip' of line 6", 7),
    "zero Frame Time": (_set(673, "Frame Time: 0"), "Frame Time must be positive", 673),
    "negative Frame Time": (_set(673, "Frame Time:\t-0.016667"), "Frame Time must be positive",
                            673),
    "duplicate joint name": (_set(10, "        JOINT CC_Base_Hip"), "duplicate joint name "
                             "'CC_Base_Hip' (first on line 6)", 10),
    "second ROOT": (lambda ls: ls.__setitem__(slice(670, 670), ["ROOT b", "{", "OFFSET 0 0 0",
                                                                "CHANNELS 0", "}"]),
                    "a second ROOT 'b'", 671),
    "not a BVH file": (_set(1, "HIERARCH"), "expected HIERARCHY", 1),
    "NUL byte in the frames": (lambda ls: ls.__setitem__(_frame(9) - 1, ls[_frame(9) - 1] + "\0"),
                               "binary data (byte 0x00", _frame(9)),
    "binary junk in the hierarchy": (_set(30, "\x01\x02\x03\x04"), "binary data (byte 0x01", 30),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_bvh_input_names_file_and_line(case, tmp_path):
    edit, message, line = BAD[case]
    path = tmp_path / "002_01.bvh"
    path.write_bytes(_edit(edit))
    with pytest.raises(BvhError) as info:
        read_bvh(path)
    err = info.value
    assert message in str(err)
    assert err.file == str(path) and err.line is not None and err.line >= 1
    assert str(err).startswith(f"{path}:{err.line}: ")
    if line is not None:
        assert err.line == line, str(err)


def test_non_utf8_text_is_refused_with_its_line():
    lines = _lines()
    with pytest.raises(BvhError, match="byte 0xe9 is not UTF-8") as info:
        parse_bvh("\n".join(lines[:9]).encode() + b"\n    JOINT Caf\xe9\n" +
                  "\n".join(lines[10:]).encode(), path="x.bvh")
    assert info.value.line == 10
    raw = [line.encode() for line in lines]
    words = raw[699].split()
    words[3] = b"\xff\xfe"
    raw[699] = b" ".join(words)
    with pytest.raises(BvhError,
                       match="frame 27, RL_BoneRoot Zrotation: .* is not a number") as info:
        parse_bvh(b"\n".join(raw))
    assert info.value.line == 700


def test_missing_files_and_folders(tmp_path):
    with pytest.raises(NotFoundError):
        read_bvh(tmp_path / "nothing.bvh")
    with pytest.raises(BvhError, match="folder"):
        read_bvh(tmp_path)
    assert issubclass(bmsdb.BvhError, bmsdb.ParseError)


# ---- the document's meaning, checked against bvhio -------------------------------------
def _bvhio_positions(path, frames):
    """World positions (file units) of every joint at the given frames, by bvhio."""
    bvhio = pytest.importorskip("bvhio", reason="bvhio (the test extra) is not installed")
    root = bvhio.readAsHierarchy(str(path))
    layout = [joint for joint, _, _ in root.layout()]
    out = []
    for frame in frames:
        root.loadPose(frame)
        out.append([[float(c) for c in joint.PositionWorld] for joint in layout])
    return [joint.Name for joint in layout], np.array(out)


def _sample(n: int, count: int = 25) -> list[int]:
    return sorted(set(np.linspace(0, n - 1, count).round().astype(int).tolist()))


def _plain_positions(doc: BvhDocument, frames) -> np.ndarray:
    joints = [{"offset": j.offset, "channels": j.channels, "parent": j.parent,
               "end_site": j.end_site} for j in doc.joints]
    return np.array([plain_world_positions(joints, doc.values[f].tolist())[0] for f in frames])


@pytest.mark.parametrize("path", every_bvh_file(), ids=_id)
def test_forward_kinematics_of_the_document_agrees_with_bvhio(path):
    """To 1e-6 m (positions are in cm) per metre that the frame's farthest joint
    stands from the origin, at least 1e-6 m: bvhio computes in float32 (glm.vec3,
    glm.quat), and these clips move up to 5.7 m from the origin (measured: at most
    0.88e-6 m per metre, 2.1e-6 m in all)."""
    doc = read_bvh(path)
    frames = _sample(doc.frames)
    names, theirs = _bvhio_positions(path, frames)
    assert names == [j.name for j in doc.joints]
    ours = _plain_positions(doc, frames)
    farthest = np.linalg.norm(ours, axis=-1).max(axis=1)              # cm, per frame
    tolerance = 1e-4 * np.maximum(1.0, farthest / 100)                 # 1e-6 m per metre
    error = np.abs(ours - theirs).max(axis=(1, 2))
    assert (error <= tolerance).all(), (error.max(), (error / tolerance).max())


def _convention_files() -> list:
    """The fixture, a Bandai walk, and the iClone clip whose root has an OFFSET."""
    names = ("bandai/dataset-1_walk_normal_001.bvh", "iclone/006_02.bvh")
    shared = [SHARED_BVH / n for n in names if (SHARED_BVH / n).is_file()]
    return every_bvh_file()[:1] + (shared or every_bvh_file()[1:2])


@pytest.mark.parametrize("path", _convention_files(), ids=_id)
def test_other_conventions_disagree_with_bvhio(path):
    """The check above can fail: channels multiplied in reverse order, or position
    channels added to the OFFSET, put joints centimetres off."""
    doc = read_bvh(path)
    frames = _sample(doc.frames, 5)
    _, theirs = _bvhio_positions(path, frames)
    reversed_order = BvhDocument(tuple(replace(j, channels=_reverse_rotations(j.channels))
                                       for j in doc.joints),
                                 doc.frame_time, _reverse_rotation_columns(doc))
    assert np.abs(_plain_positions(reversed_order, frames) - theirs).max() > 1.0   # cm
    moved = [j for j in doc.joints if any("position" in c for c in j.channels) and any(j.offset)]
    if path != FIXTURE:     # the fixture's root has a zero OFFSET: adding changes nothing
        assert moved
        added = BvhDocument(tuple(replace(j, offset=(0.0, 0.0, 0.0)) if j in moved else j
                                  for j in doc.joints), doc.frame_time, _offsets_added(doc))
        assert np.abs(_plain_positions(added, frames) - theirs).max() > 1.0


def _reverse_rotations(channels):
    rotations = iter([c for c in channels if "rotation" in c][::-1])
    return tuple(next(rotations) if "rotation" in c else c for c in channels)


def _reverse_rotation_columns(doc):
    values = doc.values.copy()
    for joint, cols in zip(doc.joints, doc.channel_columns()):
        at = [cols.start + k for k, c in enumerate(joint.channels) if "rotation" in c]
        values[:, at] = values[:, at[::-1]]
    return values


def _offsets_added(doc):
    values = doc.values.copy()
    for joint, cols in zip(doc.joints, doc.channel_columns()):
        for k, channel in enumerate(joint.channels):
            if "position" in channel:
                values[:, cols.start + k] += joint.offset["XYZ".index(channel[0])]
    return values
