"""The BVH stream reader on a real file, and live analysis over TCP on loopback:
a client streams a real BVH clip, events arrive in order and in time; a second
take after a disconnect; malformed lines and a header that does not fit."""
from __future__ import annotations

import socket
import threading
import time

import numpy as np
import pytest

import bmsdb
from bmsdb.errors import ParameterError
from bmsdb.io.bvh import read_bvh
from bmsdb.io.bvh_stream import (BvhStreamParser, FrameLine, StreamError, TakeEnd, TakeStart,
                                 paced, read_stream)
from bmsdb.live import LiveSession, listen_tcp, parse_listen_address
from conftest import FIXTURES

BVH = FIXTURES.parent / "bvh" / "002_01.bvh"


def split(text: str):
    lines = text.splitlines()
    end = next(k for k, line in enumerate(lines) if line.startswith("Frame Time"))
    return lines[:end + 1], lines[end + 1:]


@pytest.fixture(scope="module")
def bvh_text():
    return BVH.read_text()


# ---- the reader -----------------------------------------------------------------------------
def test_a_streamed_file_gives_the_files_frames(bvh_text):
    doc = read_bvh(BVH)
    items = list(read_stream(bvh_text.splitlines()))
    assert isinstance(items[0], TakeStart) and items[0].fps == 60.0 and items[0].frames == 171
    assert items[0].document.joints == doc.joints
    frames = [i for i in items if isinstance(i, FrameLine)]
    np.testing.assert_array_equal(np.array([f.values for f in frames]), doc.values)
    assert [f.index for f in frames] == list(range(171))
    assert items[-1] == TakeEnd(1, 171, "frames")


def test_bytes_cut_anywhere_read_the_same(bvh_text):
    data = bvh_text.encode()
    parser = BvhStreamParser()
    items = []
    for k in range(0, len(data), 997):
        items += parser.feed(data[k:k + 997])
    items += parser.close()
    values = np.array([i.values for i in items if isinstance(i, FrameLine)])
    np.testing.assert_array_equal(values, read_bvh(BVH).values)


def test_frames_zero_or_missing_malformed_lines_and_a_second_take(bvh_text):
    header, frames = split(bvh_text)
    open_ended = [line for line in header if not line.startswith("Frames:")]   # no Frames: at all
    zero = [("Frames: 0" if line.startswith("Frames:") else line) for line in header]
    stream = open_ended + frames[:5] + ["1 2 3", " ".join(["abc"] * 306), "\xff"] + frames[5:8] \
        + zero + frames[:3]
    items = list(read_stream(stream))
    kinds = [type(i).__name__ for i in items]
    starts = [i for i in items if isinstance(i, TakeStart)]
    errors = [i for i in items if isinstance(i, StreamError)]
    assert [s.take for s in starts] == [1, 2] and [s.frames for s in starts] == [0, 0]
    first_bad = len(open_ended) + 6                  # stream line numbers, 1-based
    assert [e.line for e in errors] == [first_bad, first_bad + 1, first_bad + 2]
    assert "too few" in errors[0].message and "'abc' is not a number" in errors[1].message
    ends = [i for i in items if isinstance(i, TakeEnd)]
    assert ends == [TakeEnd(1, 8, "header"), TakeEnd(2, 3, "end")]
    assert kinds.count("FrameLine") == 11


def test_a_header_that_does_not_fit_its_frames_is_refused(bvh_text):
    header, frames = split(bvh_text)
    k = next(i for i, line in enumerate(header) if "CHANNELS 3" in line)
    short = header[:k] + [header[k].replace("CHANNELS 3 Zrotation Yrotation Xrotation",
                                            "CHANNELS 2 Zrotation Yrotation")] + header[k + 1:]
    broken = ["HIERARCHY", "ROOT hips", "{", "OFFSET 0 0", "}", "MOTION", "Frame Time: 0.1", "1"]
    items = list(read_stream(short + frames[:3] + broken + header + frames[:2]))
    errors = [i for i in items if isinstance(i, StreamError)]
    assert "header has 305 channels but the first frame line has 306 values" in errors[0].message
    assert "take refused" in errors[0].message and errors[0].line == len(short) + 1
    assert "OFFSET needs 3 numbers" in errors[1].message
    assert errors[1].line == len(short) + 3 + 4
    starts = [i for i in items if isinstance(i, TakeStart)]
    assert len(starts) == 1 and len([i for i in items if isinstance(i, FrameLine)]) == 2


def test_frame_time_may_come_from_the_caller(bvh_text):
    header, frames = split(bvh_text)
    bare = [line for line in header if not line.startswith(("Frames:", "Frame Time"))]
    refused = list(read_stream(bare + frames[:2]))
    assert isinstance(refused[0], StreamError) and "Frame Time" in refused[0].message
    given = list(read_stream(bare + frames[:2], fps=60.0))
    assert isinstance(given[0], TakeStart) and given[0].fps == 60.0
    assert len([i for i in given if isinstance(i, FrameLine)]) == 2


def test_paced_keeps_the_real_rate():
    clock = [0.0]
    slept = []

    def sleep(s):
        slept.append(s)
        clock[0] += s

    out = list(paced(np.zeros((5, 2)), 10.0, 2.0, clock=lambda: clock[0], sleep=sleep))
    assert [k for k, _ in out] == list(range(5))
    assert clock[0] == pytest.approx(4 / 20.0)
    with pytest.raises(ParameterError):
        list(paced(np.zeros((1, 1)), 10.0, 0.0))


def test_listen_addresses():
    assert parse_listen_address("tcp://127.0.0.1:7001") == ("127.0.0.1", 7001)
    for bad in ("udp://127.0.0.1:7001", "127.0.0.1", "tcp://:7001", "tcp://127.0.0.1:99999"):
        with pytest.raises(ParameterError):
            parse_listen_address(bad)


# ---- over TCP ---------------------------------------------------------------------------------
class Listener:
    """listen_tcp in a thread on a free loopback port; events with arrival times."""

    def __init__(self, connections: int):
        self.events: list[tuple[float, dict]] = []
        self.address = None
        self.stop = threading.Event()
        bound = threading.Event()

        def on_listening(address):
            self.address = address
            bound.set()

        self.thread = threading.Thread(target=listen_tcp, args=(
            "tcp://127.0.0.1:0", lambda: LiveSession(self.record)),
            kwargs=dict(on_listening=on_listening, connections=connections, stop=self.stop),
            daemon=True)
        self.thread.start()
        assert bound.wait(10)

    def record(self, event):
        self.events.append((time.monotonic(), event))

    def wait(self, predicate, timeout=60.0):
        deadline = time.monotonic() + timeout
        while not predicate([e for _, e in self.events]):
            assert time.monotonic() < deadline, [e for _, e in self.events]
            time.sleep(0.02)


def send_paced(address, header, frames, fps):
    """A client: the header at once, then one frame line per frame at its rate."""
    sent = {}
    with socket.create_connection(address) as conn:
        conn.sendall(("\n".join(header) + "\n").encode())
        start = time.monotonic()
        for k, line in enumerate(frames):
            wait = start + k / fps - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            conn.sendall((line + "\n").encode())
            sent[k] = time.monotonic()
    return sent


def test_a_client_streams_a_real_clip_and_the_events_arrive_in_order_and_in_time(bvh_text):
    header, frames = split(bvh_text)
    listener = Listener(connections=2)
    clip = bmsdb.read_clip(BVH)
    bad = ["1 2 3", "not numbers " * 153]         # malformed lines in the middle
    sent = send_paced(listener.address, header, frames[:100] + bad + frames[100:], clip.fps)
    listener.wait(lambda ev: any(e["event"] == "take" and e["state"] == "end" for e in ev))
    # a second take on a new connection, after the disconnect
    send_paced(listener.address, header, frames[:60], clip.fps * 4)
    listener.wait(lambda ev: sum(e["event"] == "take" and e["state"] == "end" for e in ev) == 2)
    listener.thread.join(10)
    events = [e for _, e in listener.events]
    takes = [e for e in events if e["event"] == "take"]
    assert [(e["take"], e["state"]) for e in takes] == [(1, "begin"), (1, "end"), (1, "begin"),
                                                      (1, "end")]
    assert takes[1]["frames"] == 171 and takes[3]["frames"] == 60
    errors = [e for e in events if e["event"] == "error"]
    assert [e["line"] for e in errors] == [len(header) + 101, len(header) + 102]
    assert "too few" in errors[0]["message"] and "not a number" in errors[1]["message"]
    first = events[:events.index(takes[1]) + 1]
    assert [e["t"] for e in first] == sorted(e["t"] for e in first)       # in stream order
    # in time: each motif event soon after the line of its frame was sent (the
    # first second of a BVH take is held to settle its skeleton, then caught up)
    motifs = [(at, e) for at, e in listener.events[:len(first)] if e.get("motif")]
    assert motifs, "the walk gives motif events"
    for at, e in motifs:
        frame = int(round(e["t"] * clip.fps))
        line = frame + (len(bad) if frame >= 100 else 0)
        assert at - sent[min(line, len(sent) - 1)] < 2.5, (at - sent[min(line, len(sent) - 1)], e)
