"""The HDF5 clip file: layout, exact round trip, versions, derived data."""
from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

import bmsdb
from bmsdb.errors import FormatVersionError, IntegrityError, ParameterError, StoreError
from bmsdb.store.hdf5 import (FORMAT_VERSION, ClipFile, get_derived_from, put_derived,
                              read_clip_file, write_clip_file)
from conftest import FIXTURES
from test_archive_support import SHEET, same_bits


@pytest.fixture
def walk_file(tmp_path, fixtures_dir):
    clip = bmsdb.read_clip(fixtures_dir / "07_01.amc", meta=SHEET)
    asf_text = (fixtures_dir / "07.asf").read_text()
    path = tmp_path / "07_01.h5"
    write_clip_file(path, clip, skeleton_text=asf_text, content_sha256="0" * 64)
    return path, clip


def test_round_trip_is_bit_identical(walk_file):
    path, clip = walk_file
    back = read_clip_file(path)
    assert back.name == clip.name and back.fps == clip.fps and back.frames == clip.frames
    assert same_bits(back.motion.values, clip.motion.values)
    assert back.motion.layout == clip.motion.layout
    assert back.motion.angle_unit == clip.motion.angle_unit
    assert back.motion.first_frame == clip.motion.first_frame
    assert same_bits(back.quaternions, clip.quaternions)
    assert same_bits(back.translation, clip.translation)
    assert back.metadata == clip.metadata
    assert back.skeleton.names == clip.skeleton.names
    assert back.to_amc_text() == clip.to_amc_text()


def test_layout_versions_chunks_and_compression(walk_file):
    path, clip = walk_file
    with h5py.File(path, "r") as h5:
        for group in ("/", "/motion", "/skeleton", "/derived"):
            assert h5[group].attrs["format_version"] == FORMAT_VERSION
        q = h5["quaternions"]
        assert q.shape == (clip.frames, len(clip.skeleton.names), 4)
        assert q.compression == "gzip" and q.shuffle and q.chunks[1:] == q.shape[1:]
        # version 4: each group's attributes are one JSON header beside format_version
        root, motion, skeleton = (json.loads(h5[g].attrs["header"]) for g in
                                  ("/", "/motion", "/skeleton"))
        assert set(h5.attrs) == {"format", "format_version", "header"}
        assert set(h5["motion"].attrs) == set(h5["skeleton"].attrs) == {"format_version", "header"}
        assert motion["encoding"] == "decimal" and motion["angle_unit"] == "deg"
        assert motion["layout"][0][0] == "root" and motion["extras"] == clip.motion.extras
        assert h5["motion/mantissa"].shape == clip.motion.values.shape
        assert h5["translation"].shape == (clip.frames, 3) and root["translation_unit"] == "m"
        assert h5["quaternions"].attrs["components"] == "w x y z"
        assert skeleton["metres_per_unit"] == pytest.approx(0.0254 / 0.45)
        assert h5["skeleton/text"].asstr()[()] == (FIXTURES / "07.asf").read_text()
        assert root["fps"] == 120.0 and root["metadata"] == clip.metadata


@pytest.mark.parametrize("storage", ["float32", "none"])
def test_smaller_quaternion_storage_still_loads_exact_clips(tmp_path, fixtures_dir, storage):
    clip = bmsdb.read_clip(fixtures_dir / "09_06.amc")
    path = tmp_path / "c.h5"
    write_clip_file(path, clip, skeleton_text=(fixtures_dir / "09.asf").read_text(),
                    content_sha256="0" * 64, quaternions=storage)
    with ClipFile(path) as f:
        stored = f.read_quaternions()
        assert f.quaternion_storage == storage
        back = f.to_clip()
    if storage == "none":
        assert stored is None
    else:
        assert stored.dtype == np.float32 and np.abs(stored - clip.quaternions).max() < 1e-6
    # recomputed from the exact values by the same code: the same bits
    assert same_bits(back.quaternions, clip.quaternions)


def test_newer_format_version_is_refused_naming_the_file(walk_file):
    path, _ = walk_file
    for group in ("/", "/motion", "/derived"):
        with h5py.File(path, "r+") as h5:
            h5[group].attrs["format_version"] = FORMAT_VERSION + 1
        with pytest.raises(FormatVersionError) as err:
            ClipFile(path)
        assert err.value.file == str(path) and group.rstrip("/") in str(err.value)
        with h5py.File(path, "r+") as h5:
            h5[group].attrs["format_version"] = FORMAT_VERSION


def test_changed_arrays_fail_the_payload_hash(walk_file):
    path, _ = walk_file
    with h5py.File(path, "r+") as h5:
        h5["translation"][5, 1] += 1e-9
    with pytest.raises(IntegrityError):
        read_clip_file(path)
    assert read_clip_file(path, verify=False).frames == 316


def test_unreadable_files_are_store_errors(tmp_path, walk_file):
    path, _ = walk_file
    truncated = tmp_path / "truncated.h5"
    truncated.write_bytes(path.read_bytes()[:5000])
    with pytest.raises(StoreError) as err:
        ClipFile(truncated)
    assert err.value.file == str(truncated)
    with pytest.raises(StoreError):
        ClipFile(tmp_path / "absent.h5")
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as h5:
        h5["x"] = 1
    with pytest.raises(StoreError, match="not a bmsdb clip file"):
        ClipFile(other)


def test_derived_data_is_keyed_by_its_parameters(tmp_path, walk_file):
    path, clip = walk_file
    params = {"joints": "paper", "metric": "paper", "decimate": 4}
    assert get_derived_from(path, "spectrum-summary", params) is None
    band = np.linspace(0, 1, 50)
    put_derived(path, tmp_path / "t1.part", "spectrum-summary", params,
                {"band": band, "count": np.int64(3)})
    put_derived(path, tmp_path / "t2.part", "spectrum-summary", dict(params, decimate=8),
                {"band": band[::2]})
    got = get_derived_from(path, "spectrum-summary", {"decimate": 4, "metric": "paper",
                                                      "joints": "paper"})  # any key order
    assert same_bits(got["band"], band) and got["count"] == 3
    assert same_bits(get_derived_from(path, "spectrum-summary",
                                      dict(params, decimate=8))["band"], band[::2])
    # replacing an entry keeps one copy, and the clip itself is untouched
    size = path.stat().st_size
    for _ in range(3):
        put_derived(path, tmp_path / "t3.part", "spectrum-summary", params, {"band": band + 1})
    assert path.stat().st_size <= size + 4096
    assert same_bits(get_derived_from(path, "spectrum-summary", params)["band"], band + 1)
    with ClipFile(path) as f:
        assert len(f.derived_entries()) == 2
        f.verify()
    assert same_bits(read_clip_file(path).motion.values, clip.motion.values)
    assert not list(tmp_path.glob("*.part"))


def test_derived_data_refuses_what_it_cannot_key_or_store(tmp_path, walk_file):
    path, _ = walk_file
    temp = tmp_path / "t.part"
    with pytest.raises(ParameterError):
        put_derived(path, temp, "bad/kind", {}, {"a": np.zeros(2)})
    with pytest.raises(ParameterError):
        put_derived(path, temp, "k", {"f": float("nan")}, {"a": np.zeros(2)})
    with pytest.raises(ParameterError):
        put_derived(path, temp, "k", {"x": object()}, {"a": np.zeros(2)})
    with pytest.raises(ParameterError):
        put_derived(path, temp, "k", {}, {"a": np.array(["text"])})
    with pytest.raises(ParameterError):
        put_derived(path, temp, "k", {}, {})
    assert not temp.exists()
