"""The AMC reader: fast and plain paths agree, any bone order, CRLF/LF, and
every kind of bad input gives an AmcError naming the file and line."""
from __future__ import annotations

import random

import numpy as np
import pytest

import bmsdb
from bmsdb.errors import AmcError, BmsdbError, NotFoundError
from bmsdb.io.amc import _plain_body, _parse_header, channel_layout, parse_amc, read_amc
from conftest import FIXTURES


@pytest.fixture(scope="module")
def skeleton():
    return bmsdb.read_asf(FIXTURES / "09.asf")


@pytest.fixture(scope="module")
def run_bytes():
    return (FIXTURES / "09_06.amc").read_bytes()


def _lines(data: bytes) -> list[bytes]:
    return data.replace(b"\r\n", b"\n").split(b"\n")


def test_fast_and_plain_paths_agree(skeleton, run_bytes):
    fast = parse_amc(run_bytes, skeleton)
    header, offset, line = _parse_header(run_bytes, "x")
    plain, first = _plain_body(run_bytes[offset:].decode(), line, channel_layout(skeleton),
                               skeleton, "x")
    np.testing.assert_array_equal(fast.values, plain)
    assert fast.first_frame == first == 1 and fast.frames == 141


def test_line_endings_and_bone_order_do_not_matter(skeleton, run_bytes):
    reference = parse_amc(run_bytes, skeleton).values
    lf = run_bytes.replace(b"\r\n", b"\n")
    crlf = lf.replace(b"\n", b"\r\n")
    np.testing.assert_array_equal(parse_amc(lf, skeleton).values, reference)
    np.testing.assert_array_equal(parse_amc(crlf, skeleton).values, reference)
    # shuffle the bone lines inside every frame
    rng = random.Random(3)
    out, block = [], []
    for line in _lines(run_bytes):
        if line.strip().isdigit():
            rng.shuffle(block)
            out += block + [line]
            block = []
        elif line[:1].isalpha():
            block.append(line)
        else:
            out.append(line)
    rng.shuffle(block)
    out += block
    np.testing.assert_array_equal(parse_amc(b"\n".join(out), skeleton).values, reference)


def test_radians_and_exotic_number_spellings(skeleton, run_bytes):
    text = run_bytes.decode().replace(":DEGREES", ":RADIANS")
    motion = parse_amc(text, skeleton)
    assert motion.angle_unit == "rad"
    # long mantissas and big exponents leave the fast path but read the same
    spelled = text.replace("root ", "root 1.00000000000000000001e0 ", 1).replace(
        "root 1.00000000000000000001e0 ", "root ", 1)
    assert np.array_equal(parse_amc(spelled, skeleton).values, motion.values)
    lines = text.splitlines()
    k = next(i for i, l in enumerate(lines) if l.startswith("lowerback"))
    lines[k] = "lowerback 1.234567890123456789e-30 +5E+2 -0.0000000000000000000000001"
    values = parse_amc("\n".join(lines), skeleton).values
    col = parse_amc(text, skeleton).columns()["lowerback"]
    assert values[0, col].tolist() == [1.234567890123456789e-30, 500.0, -1e-25]


def _damaged(run_bytes, edit) -> bytes:
    lines = run_bytes.decode().replace("\r\n", "\n").split("\n")
    edit(lines)
    return "\n".join(lines).encode()


def _first(lines, prefix, after=0):
    return next(i for i, l in enumerate(lines) if i >= after and l.startswith(prefix))


BAD = {
    "empty file": (lambda ls: ls.clear(), "empty file", None),
    "truncated last frame": (lambda ls: ls.__delitem__(slice(len(ls) - 10, None)),
                             "truncated", None),
    "bone the ASF lacks": (lambda ls: ls.insert(_first(ls, "root") + 1, "lnose 1 2 3"),
                           "'lnose' is not in the skeleton", 6),
    "bone missing from a frame": (lambda ls: ls.__delitem__(_first(ls, "lhumerus", 40)),
                                  "lacks bone lhumerus", None),
    "too many values": (lambda ls: ls.__setitem__(_first(ls, "rtibia"), "rtibia 1 2"),
                        "needs 1 value, got 2", None),
    "too few values": (lambda ls: ls.__setitem__(_first(ls, "root"), "root 1 2 3 4 5"),
                       "needs 6 values, got 5", 5),
    "a non-number": (lambda ls: ls.__setitem__(_first(ls, "thorax"), "thorax 1 x2 3"),
                     "'x2' is not a number", None),
    "NaN": (lambda ls: ls.__setitem__(_first(ls, "thorax"), "thorax 1 nan 3"),
            "not a finite number", None),
    "inf": (lambda ls: ls.__setitem__(_first(ls, "thorax"), "thorax 1 -inf 3"),
            "not a finite number", None),
    "huge number": (lambda ls: ls.__setitem__(_first(ls, "thorax"), "thorax 1 1e999 3"),
                    "not a finite number", None),
    "frames out of sequence": (lambda ls: ls.__setitem__(_first(ls, "3"), "5"),
                               "out of sequence", None),
    "bone twice in a frame": (lambda ls: ls.insert(_first(ls, "root") + 1, ls[_first(ls, "root")]),
                              "appears twice", 6),
    "unknown header": (lambda ls: ls.insert(1, ":FOO"), "unknown header keyword", 2),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_amc_input_names_file_and_line(case, skeleton, run_bytes, tmp_path):
    edit, message, line = BAD[case]
    path = tmp_path / "09_06.amc"
    path.write_bytes(_damaged(run_bytes, edit))
    with pytest.raises(AmcError) as info:
        read_amc(path, skeleton)
    err = info.value
    assert message in str(err)
    assert err.file == str(path) and err.line is not None and err.line >= 1
    assert str(err).startswith(f"{path}:{err.line}: ")
    if line is not None:
        assert err.line == line


def test_binary_junk_is_refused_with_its_line(skeleton, tmp_path):
    path = tmp_path / "junk.amc"
    path.write_bytes(b":FULLY-SPECIFIED\n:DEGREES\n1\n" + bytes(range(256)) * 4)
    with pytest.raises(AmcError, match="binary data") as info:
        read_amc(path, skeleton)
    assert info.value.line == 4


def test_truncated_mid_line_reports_the_last_line(skeleton, run_bytes, tmp_path):
    path = tmp_path / "cut.amc"
    data = run_bytes.replace(b"\r\n", b"\n")
    path.write_bytes(data[: len(data) - 25])
    with pytest.raises(AmcError) as info:
        read_amc(path, skeleton)
    assert info.value.line == data[: len(data) - 25].count(b"\n") + 1


def test_missing_files(tmp_path):
    with pytest.raises(NotFoundError):
        bmsdb.read_clip(tmp_path / "nothing.amc")
    lone = tmp_path / "42_01.amc"
    lone.write_bytes((FIXTURES / "09_06.amc").read_bytes())
    with pytest.raises(NotFoundError, match="42.asf") as info:
        bmsdb.read_clip(lone)
    assert info.value.file == str(lone)
    with pytest.raises(BmsdbError, match="folder"):
        bmsdb.read_clip(tmp_path, asf=FIXTURES / "09.asf")
