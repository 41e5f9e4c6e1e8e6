"""Fuzzed readers: mutated real ASF, AMC and BVH files give a result or a BmsdbError
naming file and line — nothing else, in bounded time and memory.

Mutations start from every real file in fixtures/ and the shared CMU and BVH folders:
truncations at every kind of boundary, bit flips, swapped and duplicated tokens,
huge and tiny numbers, NaN spellings, non-UTF-8 bytes, endless lines, a million
bones. Inputs that once broke a reader are kept in fixtures/fuzz/ and replayed.
"""
from __future__ import annotations

import random
import signal
import tracemalloc
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import bmsdb
from bmsdb.errors import BmsdbError
from bmsdb.io.amc import parse_amc
from bmsdb.io.asf import parse_asf
from bmsdb.io.bvh import BvhDocument, parse_bvh
from conftest import FIXTURES, ROOT, SHARED_CMU
from test_io_bvh import FIXTURE as BVH_FIXTURE
from test_io_bvh import SHARED_BVH

REGRESSIONS = ROOT / "fixtures" / "fuzz"
NAN_SPELLINGS = ["nan", "NaN", "-nan", "+NAN", "inf", "-inf", "Infinity", "1e999", "-1e400",
                 "nan(0x1)", "1.#QNAN", "1.#INF"]
NUMBERS = ["1e308", "-1e308", "1e-400", "4.9e-324", "123456789012345678901234567890",
           "0x1p3", "1_000", "--1", "1e", ".", "+", "١٢٣", "1e+", "0e0", "-0"]
#: a guard against hangs, not a speed test: CPU seconds of this process, so that
#: other jobs on the machine cannot trip it (a wall-clock alarm did, at load 13)
HANG_LIMIT_S = 30


def real_files(pattern: str) -> list[Path]:
    files = sorted(FIXTURES.glob(pattern))
    if SHARED_CMU.is_dir():
        files += sorted(SHARED_CMU.glob(pattern))[:6]
    return files


@contextmanager
def no_hang(seconds: int = HANG_LIMIT_S):
    def alarm(*_):
        raise TimeoutError(f"a reader ran for more than {seconds} CPU seconds")
    old = signal.signal(signal.SIGPROF, alarm)
    signal.setitimer(signal.ITIMER_PROF, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_PROF, 0)
        signal.signal(signal.SIGPROF, old)


@contextmanager
def traced_peak():
    """Peak traced bytes of the block, as a one-element list filled on exit; tracing
    always stops, so a failing case cannot leave the rest of the worker's tests
    running traced (tens of times slower)."""
    peak = [0]
    tracemalloc.start()
    try:
        yield peak
    finally:
        peak[0] = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()


def read_or_refuse(kind: str, data: bytes, skeleton=None):
    """Parse; return the result or the BmsdbError. Anything else fails the test."""
    path = f"fuzzed.{kind}"
    with no_hang():
        try:
            if kind == "asf":
                from bmsdb.io._text import decode_text
                from bmsdb.errors import AsfError
                return parse_asf(decode_text(data, path, "ASF", AsfError), path=path)
            if kind == "bvh":
                return parse_bvh(data, path=path)
            return parse_amc(data, skeleton, path=path)
        except BmsdbError as exc:
            assert exc.file == path, f"error without the file: {exc!r}"
            assert exc.line is not None and exc.line >= 1, f"error without a line: {exc!r}"
            return exc


def check_result(result):
    if isinstance(result, bmsdb.Motion):
        assert np.isfinite(result.values).all()
        assert result.values.ndim == 2 and result.frames >= 1
    if isinstance(result, BvhDocument):
        assert np.isfinite(result.values).all() and result.values.dtype == np.float64
        assert result.values.shape[1] == result.channel_count
        assert result.joints[0].parent == -1
        assert all(0 <= j.parent < k for k, j in enumerate(result.joints) if k)
        assert len({j.name for j in result.joints}) == len(result.joints)


# ---- deterministic mutations of real files -----------------------------------------
def truncations(data: bytes, rng: random.Random, count: int = 40) -> list[bytes]:
    """Cuts at line ends, inside tokens, inside numbers, after frame numbers, at random."""
    cuts = set()
    lines = [i for i in range(len(data)) if data[i:i + 1] == b"\n"]
    cuts.update(rng.sample(lines, min(len(lines), count // 4)))
    cuts.update(i + 1 for i in rng.sample(lines, min(len(lines), count // 4)))
    digits = [i for i in range(0, len(data), max(1, len(data) // 5000)) if data[i:i + 1].isdigit()]
    cuts.update(rng.sample(digits, min(len(digits), count // 4)))
    cuts.update(rng.randrange(len(data)) for _ in range(count // 4))
    cuts.update({0, 1, len(data) - 1, len(data) // 2})
    return [data[:c] for c in sorted(cuts)]


def token_mutations(data: bytes, rng: random.Random, count: int = 30) -> list[bytes]:
    text = data.decode("utf-8", "surrogateescape")
    lines = text.split("\n")
    out = []
    for _ in range(count):
        ls = list(lines)
        k = rng.randrange(len(ls))
        tokens = ls[k].split()
        if not tokens:
            continue
        op = rng.choice(["swap", "dup", "drop", "nan", "number", "line-swap", "line-dup"])
        if op == "swap" and len(tokens) > 1:
            a, b = rng.sample(range(len(tokens)), 2)
            tokens[a], tokens[b] = tokens[b], tokens[a]
        elif op == "dup":
            tokens.insert(rng.randrange(len(tokens) + 1), rng.choice(tokens))
        elif op == "drop":
            tokens.pop(rng.randrange(len(tokens)))
        elif op == "nan":
            tokens[rng.randrange(len(tokens))] = rng.choice(NAN_SPELLINGS)
        elif op == "number":
            tokens[rng.randrange(len(tokens))] = rng.choice(NUMBERS)
        elif op == "line-swap":
            j = rng.randrange(len(ls))
            ls[k], ls[j] = ls[j], ls[k]
        elif op == "line-dup":
            ls.insert(k, ls[k])
        if op not in ("line-swap", "line-dup"):
            ls[k] = " ".join(tokens)
        out.append("\n".join(ls).encode("utf-8", "surrogateescape"))
    return out


def byte_mutations(data: bytes, rng: random.Random, count: int = 30) -> list[bytes]:
    out = []
    for _ in range(count):
        b = bytearray(data)
        for _ in range(rng.randint(1, 8)):
            i = rng.randrange(len(b))
            op = rng.random()
            if op < 0.5:
                b[i] ^= 1 << rng.randrange(8)           # bit flip
            elif op < 0.8:
                b[i:i] = bytes([rng.choice([0xC3, 0xFF, 0x80, 0xE2, 0xA0])])  # not UTF-8
            else:
                b[i:i] = b"\x00"
        out.append(bytes(b))
    return out


@pytest.mark.parametrize("amc", real_files("*.amc"), ids=lambda p: p.name)
def test_mutated_amc_files(amc):
    skeleton = bmsdb.read_asf(bmsdb.find_asf(amc))
    rng = random.Random(amc.name)
    data = amc.read_bytes()
    if len(data) > 600_000:       # the big takes: their first 2000 lines are plenty
        data = b"\n".join(data.split(b"\n")[:2000])
    inputs = truncations(data, rng) + token_mutations(data, rng) + byte_mutations(data, rng)
    kinds = set()
    for mutated in inputs:
        result = read_or_refuse("amc", mutated, skeleton)
        check_result(result)
        kinds.add(type(result).__name__)
    assert "AmcError" in kinds            # the mutations do break things


@pytest.mark.parametrize("asf", real_files("*.asf"), ids=lambda p: p.name)
def test_mutated_asf_files(asf):
    rng = random.Random(asf.name)
    data = asf.read_bytes()
    kinds = set()
    for mutated in truncations(data, rng, 60) + token_mutations(data, rng, 60) + byte_mutations(data, rng):
        result = read_or_refuse("asf", mutated)
        kinds.add(type(result).__name__)
    assert "AsfError" in kinds


# ---- BVH ---------------------------------------------------------------------------
BVH_KEYWORDS = ["ROOT", "JOINT", "End", "Site", "{", "}", "OFFSET", "CHANNELS", "MOTION",
                "Frames:", "Frame", "Time:", "Xrotation", "Yposition", "Wrotation", "7", "-1"]


def bvh_files() -> list[Path]:
    """The fixture, and from the shared folder a Bandai walk and the iClone clip
    with the root OFFSET (the three layouts: Bandai, iClone with and without RL_BoneRoot)."""
    names = ("bandai/dataset-1_walk_normal_001.bvh", "iclone/006_02.bvh")
    return [BVH_FIXTURE] + [SHARED_BVH / n for n in names if (SHARED_BVH / n).is_file()]


def first_frames(data: bytes, keep: int) -> bytes:
    """The file with only its first ``keep`` frame lines, ``Frames:`` to match."""
    head, _, body = data.partition(b"\nFrame Time:")
    time_line, _, frames = body.partition(b"\n")
    head = head[:head.rindex(b"Frames:")] + b"Frames: %d" % keep
    kept = b"\n".join(frames.split(b"\n")[:keep])
    return head + b"\nFrame Time:" + time_line + b"\n" + kept + b"\n"


def bvh_token_mutations(data: bytes, rng: random.Random, count: int = 40) -> list[bytes]:
    """Keywords, braces and channel names dropped, doubled or put where they do not belong."""
    lines = data.split(b"\n")
    hierarchy_end = lines.index(b"MOTION") + 3
    out = []
    for _ in range(count):
        ls = list(lines)
        k = rng.randrange(hierarchy_end)
        op = rng.choice(["drop-line", "dup-line", "keyword", "channel-count", "frames"])
        if op == "drop-line":
            del ls[k]
        elif op == "dup-line":
            ls.insert(k, ls[k])
        elif op == "keyword":
            words = ls[k].split() or [b""]
            words[rng.randrange(len(words))] = rng.choice(BVH_KEYWORDS).encode()
            ls[k] = b" ".join(words)
        elif op == "channel-count":
            k = next((i for i in range(k, hierarchy_end) if b"CHANNELS" in ls[i]), k)
            ls[k] = ls[k].replace(b"CHANNELS 3", b"CHANNELS %d" % rng.randrange(8))
        else:
            k = hierarchy_end - 2
            ls[k] = b"Frames: " + rng.choice([b"0", b"1", b"-1", b"99999999999999999999",
                                              b"1e3", b"", b"%d" % rng.randrange(400)])
        out.append(b"\n".join(ls))
    return out


@pytest.mark.parametrize("bvh", bvh_files(), ids=lambda p: p.name)
def test_mutated_bvh_files(bvh):
    rng = random.Random(bvh.name)
    data = first_frames(bvh.read_bytes(), 40)
    inputs = (truncations(data, rng) + token_mutations(data, rng) + byte_mutations(data, rng)
              + bvh_token_mutations(data, rng))
    kinds = set()
    for mutated in inputs:
        result = read_or_refuse("bvh", mutated)
        check_result(result)
        kinds.add(type(result).__name__)
    assert kinds == {"BvhError", "BvhDocument"}   # the mutations break things, not everything


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_random_edits_of_a_real_bvh(data):
    """Property: any splice of random bytes into a real BVH reads or is refused."""
    source = first_frames(BVH_FIXTURE.read_bytes(), 8)
    at = data.draw(st.integers(0, len(source)))
    cut = data.draw(st.integers(0, 200))
    junk = data.draw(st.one_of(st.binary(max_size=64),
                               st.sampled_from(NAN_SPELLINGS + NUMBERS + BVH_KEYWORDS)
                               .map(str.encode),
                               st.text(max_size=32).map(lambda t: t.encode("utf-8"))))
    check_result(read_or_refuse("bvh", source[:at] + junk + source[at + cut:]))


def test_pathological_bvh_inputs_are_refused_quickly_and_in_bounded_memory():
    head = ("HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 3 Xrotation Yrotation Zrotation\n}\n"
            "MOTION\n")
    deep = ("HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 0\n"
            + "".join(f"JOINT j{k}\n{{\nOFFSET 0 0 0\nCHANNELS 0\n" for k in range(30_000)))
    cases = {
        "endless frame line": head + "Frames: 1\nFrame Time: 1\n" + "1 " * 3_000_000,
        "endless joint name": "HIERARCHY\nROOT " + "r" * 5_000_000,
        "a vast Frames: count": head + "Frames: 10000000000000000\nFrame Time: 1\n1 2 3\n",
        "a million frame lines too many": (head + "Frames: 1\nFrame Time: 1\n"
                                           + "1 2 3\n" * 1_000_000),
        "only newlines": "\n" * 2_000_000,
        "30,000 nested joints, never closed": deep,
    }
    for name, text in cases.items():
        with traced_peak() as traced:
            result = read_or_refuse("bvh", text.encode())
        peak = traced[0]
        assert isinstance(result, BmsdbError), name
        assert peak < 40 * len(text) + 50_000_000, (name, peak, len(text))
    closed = deep + "}\n" * 30_001 + "MOTION\nFrames: 0\nFrame Time: 1\n"
    assert len(read_or_refuse("bvh", closed.encode()).joints) == 30_001


def test_pathological_inputs_are_refused_quickly_and_in_bounded_memory():
    skeleton = bmsdb.read_asf(FIXTURES / "09.asf")
    asf_text = (FIXTURES / "09.asf").read_text()
    million_bones = asf_text.replace(":hierarchy", "begin\nname b\nend\n" * 1_000_000 + ":hierarchy", 1)
    head = ":FULLY-SPECIFIED\n:DEGREES\n1\n"
    cases = {
        "endless line": ("amc", (head + "root " + "1 " * 3_000_000 + "\n").encode()),
        "endless name": ("amc", (head + "r" * 5_000_000).encode()),
        "million bone lines": ("amc", (head + "lnose 1\n" * 1_000_000).encode()),
        "huge frame number": ("amc", (head.replace("\n1\n", "\n99999999999999999999999\n")).encode()),
        "only newlines": ("amc", b"\n" * 2_000_000),
        "million bones": ("asf", million_bones.encode()),
        "endless asf line": ("asf", (":version " + "x" * 5_000_000 + "\n").encode()),
    }
    for name, (kind, data) in cases.items():
        with traced_peak() as traced:
            result = read_or_refuse(kind, data, skeleton)
        peak = traced[0]
        assert isinstance(result, BmsdbError), name
        assert peak < 40 * len(data) + 50_000_000, (name, peak, len(data))


@pytest.mark.slow
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_random_edits_of_a_real_amc(data):
    """Property: any splice of random bytes into a real AMC reads or is refused."""
    source = (FIXTURES / "09_06.amc").read_bytes()[:20_000]
    skeleton = bmsdb.read_asf(FIXTURES / "09.asf")
    at = data.draw(st.integers(0, len(source)))
    cut = data.draw(st.integers(0, 200))
    junk = data.draw(st.one_of(st.binary(max_size=64),
                               st.sampled_from(NAN_SPELLINGS + NUMBERS).map(str.encode),
                               st.text(max_size=32).map(lambda t: t.encode("utf-8"))))
    check_result(read_or_refuse("amc", source[:at] + junk + source[at + cut:], skeleton))


@settings(max_examples=150, deadline=None)
@given(st.data())
def test_random_edits_of_a_real_asf(data):
    source = (FIXTURES / "09.asf").read_bytes()
    at = data.draw(st.integers(0, len(source)))
    cut = data.draw(st.integers(0, 100))
    junk = data.draw(st.one_of(st.binary(max_size=48),
                               st.sampled_from(NAN_SPELLINGS + NUMBERS + ["begin", "end", ":root", "(", ")"]).map(str.encode)))
    read_or_refuse("asf", source[:at] + junk + source[at + cut:])


def test_kept_regression_inputs():
    """Inputs that once crashed a reader (see fixtures/fuzz/README.md)."""
    skeleton = bmsdb.read_asf(FIXTURES / "09.asf")
    files = sorted(REGRESSIONS.glob("*.amc")) + sorted(REGRESSIONS.glob("*.asf"))
    assert files, "the regression inputs are kept in fixtures/fuzz/"
    for path in files:
        kind = path.suffix[1:]
        result = read_or_refuse(kind, path.read_bytes(), skeleton)
        check_result(result)
