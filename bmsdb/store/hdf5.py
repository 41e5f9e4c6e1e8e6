"""One HDF5 file per clip: the file format, its writer and its reader.

Layout, ``format_version`` 5. Every group carries its own ``format_version``
attribute and one more, ``header``: a JSON object of the group's fields (HDF5
pays about 0.2 ms for each attribute it creates; version 3 kept each field as an
attribute of its own, 48 in a clip, and JSON ones as JSON text)::

    /              attrs  format="bmsdb-clip", format_version, header: name, fps, frames,
                          source_format ("amc" | "bvh"), content_sha256 (of the motion
                          file's bytes), payload_sha256 (of the arrays and header
                          below), source, metadata (object), created_by,
                          translation_unit ("m")
    /motion        header encoding ("decimal" | "float64"), layout ([[joint,
                          [channels]], ...]), angle_unit ("deg" | "rad"),
                          translation_unit, first_frame, extras (what the format's
                          writer needs, e.g. an AMC's header comments)
        mantissa (N, C) int, exponent (N, C) int8,         value = mantissa * 10**exponent
        exception_index (K,) int64, exception_value (K,)   flat positions kept as float64
                                                           (gzipped since format 5)
        values (N, C) float64                              instead, when encoding="float64"
    /quaternions   (N, B, 4) w x y z, bone order of /skeleton/bone_names (absent
                   when the archive stores none: they follow from /motion exactly);
                   attrs components, frame
    /translation   (N, 3) float64, metres
    /skeleton      header name, format ("asf" | "bvh"), text_sha256, options (how the
                          reader was told to read it: unit, up, rig), unit (the
                          source's length unit), metres_per_unit, up, rig
        text       the skeleton's source text (the ASF file; the BVH HIERARCHY), so
                   the skeleton is rebuilt exactly by the format's reader
        joint_names (J,) strings

    /derived       attrs  format_version
        /<kind>/<key>   attrs format_version, kind, params (JSON); the arrays
    /spectra       the bilateral spectrum, :mod:`bmsdb.spectra.stored`: header
                          kind="bilateral", metric, joints, root, joint_names,
                          params (every SpectraParams field), fps, clip_frames,
                          analysis_frames (M), rate, width (W), block, angle
                          ("theta = 2*arccos(1 - D), degrees"), step_deg (band),
                          max_error_deg, far_step_deg, far_max_error_deg (the lags
                          from params.exact_lags on), coarse_step_deg, no_pair
                          (65535), codes_sha256 (of the decoded codes), coding
                          ({array: how it is coded}; an array not named is plain)
        frames (M,) int32              the analysis frames, indices of clip frames
        band/z, band/zs (M, W) uint16  round(theta/step_deg) of Z[i, i+k], Z*[i, i+k],
                                       coded {"predictor": "planar-band", "far_from",
                                       "far_factor"}: planar residuals, zig-zag
                                       (:mod:`bmsdb.store.planar`)
        coarse/z_mean, coarse/zs_mean (P, P) uint16   angle of the block mean of Z, Z*
        coarse/z_min, coarse/zs_min (P, P) uint16     least angle in the block
                                       (coarse codes in steps of coarse_step_deg),
                                       coded {"predictor": "planar-symmetric"}: the
                                       upper band (P, P) of the symmetric matrix, coded
                                       as a band

Version 4 (kept as ``fixtures/archive-v4``) has the same groups with the
spectrum's arrays as plain codes (no ``coding``; the same arrays, shapes and
dtypes, so one name reads either after decoding) and the exceptions not gzipped.

Version 3 (kept as ``fixtures/archive-v3``) has the same groups and arrays with
each header field as an attribute (``/translation`` with ``unit="m"``).
:func:`group_attrs` reads either. Version 2 has no /spectra (``check --repair``
adds one without touching the rest; the root keeps its version, and /spectra
says its own, 5). Version 1 (bmsdb 0.1,
AMC only) is still read: its /skeleton has ``asf_text``, ``asf_sha256``,
``bone_names`` and ``length_unit``, its /motion ``asf_header`` and ``comments``
attributes. The spectrum is not in the payload hash: it is derived, and repair
may replace it.

Arrays are chunked along time and stored gzip+shuffle. A published file is never
modified in place: :func:`put_derived` writes a new file and renames it over the
old, so readers need no locks and a crash leaves the old file or the new one.
"""
from __future__ import annotations

import hashlib
import json
import os
import re
import uuid
from pathlib import Path

import h5py
import numpy as np

from ..clip import Clip
from ..errors import IntegrityError, ParameterError, StoreError
from ..io.formats import format_named
from ..motion import Motion
from ..plain import to_plain
from ..skeleton import Skeleton
from ..versions import check_version, current
from ..spectra.stored import LAYOUT_VERSION as SPECTRA_LAYOUT
from ..spectra.stored import NO_PAIR, SpectraParams, StoredSpectra
from . import planar
from .encoding import decode_decimal, encode_decimal
from .folder import QUATERNION_STORAGE, fsync_dir  # noqa: F401  (QUATERNION_STORAGE: as before)

FORMAT = "bmsdb-clip"
FORMAT_VERSION = current(FORMAT)
#: the motion format each skeleton format goes with
_MOTION_FORMAT = {"asf": "amc", "bvh": "bvh"}
#: Chunks of about this many bytes: big enough for gzip, small enough to read a slice.
CHUNK_BYTES = 512 * 1024
_COMPRESSION = {"compression": "gzip", "compression_opts": 4, "shuffle": True}
_KIND = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")
_ARRAY_NAME = _KIND


def sha256_text(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


# ---- writing -----------------------------------------------------------------
def write_clip_file(path, clip: Clip, *, skeleton_text: str, content_sha256: str,
                    quaternions: str = "float64", created_by: str = "",
                    skeleton_format: str | None = None, options: dict | None = None,
                    spectra: StoredSpectra | None = None) -> str:
    """Write ``clip`` to a new file at ``path`` (a temporary name: the caller
    publishes it) and fsync it. ``skeleton_text`` is what the format's reader
    rebuilds the skeleton from (with ``options``); ``spectra`` its stored
    spectrum (``/spectra``), if computed. Returns the payload hash."""
    skeleton_format = skeleton_format or clip.skeleton.source_format or "asf"
    options = dict(options or {})
    if quaternions not in QUATERNION_STORAGE:
        raise ParameterError(f"quaternion storage must be one of {', '.join(QUATERNION_STORAGE)}")
    path = os.fspath(path)
    motion = clip.motion
    quats = None if quaternions == "none" else clip.quaternions.astype(quaternions)
    translation = np.ascontiguousarray(clip.translation, dtype=np.float64)
    header = _payload_header(FORMAT_VERSION, clip.fps, motion, clip.metadata,
                             clip.skeleton.names, sha256_text(skeleton_text), quaternions,
                             skeleton_format, options)
    payload = payload_sha256(header, motion.values, quats, translation, skeleton_text)
    try:
        with _in_memory_file() as h5:
            h5.attrs.update({"format": FORMAT, "format_version": FORMAT_VERSION})
            _set_header(h5, {"name": clip.name, "fps": clip.fps, "frames": motion.frames,
                             "source_format": _MOTION_FORMAT.get(skeleton_format, skeleton_format),
                             "content_sha256": content_sha256, "payload_sha256": payload,
                             "source": clip.source or "", "metadata": clip.metadata,
                             "created_by": created_by, "translation_unit": "m"})
            _write_motion(h5.create_group("motion"), motion)
            if quats is not None:
                _dataset(h5, "quaternions", quats).attrs.update(
                    {"components": "w x y z", "frame": "parent-relative, w >= 0"})
            _dataset(h5, "translation", translation)
            _write_skeleton(h5.create_group("skeleton"), clip.skeleton, skeleton_text,
                            skeleton_format, options)
            h5.create_group("derived").attrs["format_version"] = FORMAT_VERSION
            if spectra is not None:
                _write_spectra(h5, spectra)
            image = _file_image(h5)
        write_file_bytes(path, image)
    except OSError as exc:
        raise StoreError(f"cannot write clip file: {exc}", file=path, clip=clip.name) from None
    return payload


def _in_memory_file() -> h5py.File:
    """A new HDF5 file in memory only. Files are built there and written out by
    :func:`write_file_bytes`, so HDF5 never writes to disk itself: with HDF5 2.0,
    closing a file whose writes failed (a full disk) crashes the process."""
    # HDF5 1.10's object headers and chunk indexes: a single-chunk dataset needs no
    # B-tree, which halves a short clip's file (85 -> 54 KB for CMU 09_06)
    return h5py.File(f"bmsdb-{uuid.uuid4().hex}.h5", "w", driver="core", backing_store=False,
                     track_order=True, libver=("v110", "latest"))


def _file_image(h5: h5py.File) -> bytes:
    h5.flush()
    return h5.id.get_file_image()


def write_file_bytes(path, data: bytes) -> None:
    """Write a new file and fsync it; a full disk is an OSError (EFBIG, ENOSPC)."""
    with open(path, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())


def _write_motion(group: h5py.Group, motion: Motion) -> None:
    encoded = encode_decimal(motion.values)
    group.attrs["format_version"] = FORMAT_VERSION
    _set_header(group, {
        "encoding": "decimal" if encoded is not None else "float64",
        "layout": [[bone, list(dofs)] for bone, dofs in motion.layout],
        "angle_unit": motion.angle_unit, "translation_unit": "source length units",
        "first_frame": motion.first_frame, "extras": motion.extras})
    if encoded is None:
        _dataset(group, "values", motion.values)
        return
    _dataset(group, "mantissa", encoded.mantissa)
    _dataset(group, "exponent", encoded.exponent)
    # gzipped since format 5 (a BVH's "-0" channel is an exception in every frame:
    # 30 KB of the 63 s Bandai-Namco dance, 3 KB so)
    _dataset(group, "exception_index", encoded.exception_index)
    _dataset(group, "exception_value", encoded.exception_value)


def _write_skeleton(group: h5py.Group, skeleton: Skeleton, text: str, skeleton_format: str,
                    options: dict) -> None:
    group.attrs["format_version"] = FORMAT_VERSION
    _set_header(group, {"name": skeleton.name, "format": skeleton_format,
                        "text_sha256": sha256_text(text), "options": options,
                        "unit": skeleton.unit, "metres_per_unit": skeleton.metres_per_unit,
                        "up": skeleton.up, "rig": skeleton.rig})
    group.create_dataset("text", data=text, dtype=h5py.string_dtype())
    group.create_dataset("joint_names", data=list(skeleton.names), dtype=h5py.string_dtype())


def spectra_sha256(spectra: StoredSpectra) -> str:
    """A hash of a stored spectrum's arrays: damage shows without recomputing it."""
    h = hashlib.sha256()
    for name, array in spectra.arrays().items():
        a = np.ascontiguousarray(array)
        h.update(f"|{name}{a.dtype.str}{a.shape}|".encode())
        h.update(a.astype(a.dtype.newbyteorder("<"), copy=False).tobytes())
    return h.hexdigest()


def _write_spectra(h5: h5py.Group, spectra: StoredSpectra) -> None:
    p = spectra.params
    stored, coding = _code_spectra(spectra)
    group = h5.create_group("spectra", track_order=True)
    group.attrs["format_version"] = SPECTRA_LAYOUT
    _set_header(group, {
        "kind": "bilateral", "metric": p.metric,
        "joints": p.joints, "root": p.root, "joint_names": list(spectra.joint_names),
        "params": p.to_dict(), "fps": spectra.fps, "clip_frames": spectra.clip_frames,
        "analysis_frames": int(spectra.frames.size), "rate": spectra.rate,
        "width": spectra.width, "block": spectra.block,
        "angle": "theta = 2*arccos(1 - D), degrees" if p.metric == "paper"
                 else "theta = 2*arcsin(sqrt(D)), degrees",
        "step_deg": p.step_deg, "max_error_deg": p.max_error_deg,
        "far_step_deg": p.far_factor * p.step_deg, "far_max_error_deg": p.far_max_error_deg,
        "coarse_step_deg": p.coarse_step_deg, "no_pair": int(NO_PAIR),
        "codes_sha256": spectra_sha256(spectra), "coding": coding})
    for name, array in stored.items():
        where, _, leaf = name.rpartition("/")
        _dataset(group.require_group(where) if where else group, leaf, array)


def _code_spectra(spectra: StoredSpectra) -> tuple[dict, dict]:
    """The arrays of ``/spectra`` as format 5 stores them, and how each is coded
    (:mod:`bmsdb.store.planar`): the bands as planar residuals, their far lags in
    far steps; the symmetric coarse matrices as their upper band, likewise. An
    array the coder refuses (not the shape it expects) is stored as it is. Every
    coded array is decoded again and compared before it is written."""
    p = spectra.params
    stored, coding = {}, {}
    for name, array in spectra.arrays().items():
        how = None
        try:
            if name.startswith("band/"):
                how = {"predictor": "planar-band", "far_from": int(p.exact_lags),
                       "far_factor": p.far_factor}
                try:
                    residuals = planar.encode_band(array, how["far_from"], how["far_factor"])
                except ValueError:
                    how["far_factor"] = 1
                    residuals = planar.encode_band(array)
            elif name.startswith("coarse/"):
                how = {"predictor": "planar-symmetric"}
                residuals = planar.encode_symmetric(array)
        except ValueError:
            how = None
        if how is not None and np.array_equal(_decode_spectra_array(residuals, how), array):
            stored[name], coding[name] = residuals, how
        else:
            stored[name] = array
    return stored, coding


def _decode_spectra_array(array: np.ndarray, how: dict | None) -> np.ndarray:
    if how is None:
        return array
    if how["predictor"] == "planar-band":
        return planar.decode_band(array, int(how["far_from"]), int(how["far_factor"]))
    if how["predictor"] == "planar-symmetric":
        return planar.decode_symmetric(array)
    raise StoreError(f"unknown coding {how['predictor']!r} of a stored spectrum array")


def _set_header(group: h5py.Group, header: dict) -> None:
    """A group's attributes as one JSON ``header`` (version 4): HDF5 pays about
    0.2 ms for each attribute it creates, and a clip had 48 of them."""
    group.attrs["header"] = _json(header)


#: Attributes that versions 1-3 kept as JSON text, and a version-4 header holds
#: as JSON values.
_JSON_ATTRS = frozenset({"metadata", "layout", "extras", "options", "joint_names", "params"})


def group_attrs(group) -> dict:
    """What a group of a clip file says, one dict whatever the version: its
    ``header`` (version 4) with ``format_version``, or its attributes (1-3), the
    JSON ones parsed."""
    a = group.attrs
    if "header" in a:
        out = json.loads(a["header"])
        out["format_version"] = a.get("format_version")
        return out
    return {k: json.loads(v) if k in _JSON_ATTRS else v for k, v in a.items()}


def _dataset(group: h5py.Group, name: str, data: np.ndarray) -> h5py.Dataset:
    data = np.ascontiguousarray(data)
    if data.ndim == 0 or data.size == 0:
        return group.create_dataset(name, data=data)
    row_bytes = max(1, data.itemsize * int(np.prod(data.shape[1:])))
    rows = int(max(1, min(data.shape[0], CHUNK_BYTES // row_bytes)))
    return group.create_dataset(name, data=data, chunks=(rows,) + data.shape[1:],
                                **_COMPRESSION)


def publish(temp_path, final_path) -> None:
    """Rename a finished temporary file to its final name, durably."""
    final_path = Path(final_path)
    os.replace(temp_path, final_path)
    fsync_dir(final_path.parent)


# ---- the payload hash --------------------------------------------------------
def _payload_header(version: int, fps, motion: Motion, metadata, joint_names, text_sha256,
                    quaternions, skeleton_format: str = "asf", options=None) -> dict:
    header = {"fps": float(fps), "frames": int(motion.frames), "angle_unit": motion.angle_unit,
              "first_frame": int(motion.first_frame),
              "layout": [[bone, list(dofs)] for bone, dofs in motion.layout],
              "metadata": dict(metadata), "bone_names": list(joint_names),
              "asf_sha256": text_sha256, "quaternions": quaternions}
    if version >= 2:  # what version 1 could not say: the format, its options, extras
        header.update({"skeleton_format": skeleton_format, "options": dict(options or {}),
                       "extras": dict(motion.extras)})
    return header


def payload_sha256(header: dict, values: np.ndarray, quaternions: np.ndarray | None,
                   translation: np.ndarray, asf_text: str) -> str:
    """A hash of what a clip file says, independent of how HDF5 laid it out."""
    h = hashlib.sha256(_json(header).encode("utf-8"))
    for array in (values, quaternions, translation):
        if array is not None:
            a = np.ascontiguousarray(array)
            h.update(f"|{a.dtype.str}{a.shape}|".encode())
            h.update(a.astype(a.dtype.newbyteorder("<"), copy=False).tobytes())
    h.update(asf_text.encode("utf-8"))
    return h.hexdigest()


# ---- reading -----------------------------------------------------------------
#: What h5py and the decoders raise when a file is damaged (bit flips, truncation):
#: a broken B-tree is a KeyError, a bad attribute an OSError, a flipped string a
#: UnicodeDecodeError, flipped JSON a ValueError.
_DAMAGE = (OSError, KeyError, ValueError, TypeError, RuntimeError, UnicodeError)


def _damaged(path, exc: BaseException) -> StoreError:
    return StoreError(f"cannot read the clip file, it is damaged ({type(exc).__name__}: {exc}); "
                      "run `bmsdb check`", file=path)


class ClipFile:
    """A clip file opened for reading; use it as a context manager.

    Raises :class:`FormatVersionError` when a group was written by a newer
    format, :class:`StoreError` when the file is not a readable clip file;
    whatever h5py raises on a damaged file inside the ``with`` block leaves it
    as a :class:`StoreError` naming the file.
    """

    def __init__(self, path):
        self.path = os.fspath(path)
        try:
            self._h5 = h5py.File(self.path, "r", locking=False)
        except FileNotFoundError:
            raise StoreError("clip file is missing", file=self.path) from None
        except OSError as exc:
            raise StoreError(f"cannot read clip file: {exc}", file=self.path) from None
        try:
            if self._h5.attrs.get("format") != FORMAT:
                raise StoreError("not a bmsdb clip file", file=self.path)
            self.version = check_format_version(self._h5, self.path)
            self._root = group_attrs(self._h5)
            for group in (self._group("motion"), self._group("skeleton"),
                          self._group("derived")):
                check_format_version(group, self.path)
            if "spectra" in self._h5:
                check_format_version(self._h5["spectra"], self.path)
        except BaseException as exc:
            self._h5.close()
            if isinstance(exc, _DAMAGE):
                raise _damaged(self.path, exc) from exc
            raise

    def _group(self, name: str) -> h5py.Group:
        try:
            return self._h5[name]
        except KeyError:
            raise StoreError(f"clip file lacks its /{name} group", file=self.path) from None

    def close(self) -> None:
        self._h5.close()

    def __enter__(self) -> "ClipFile":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()
        if isinstance(exc, _DAMAGE):
            raise _damaged(self.path, exc) from exc

    # ---- what the root says -------------------------------------------------
    @property
    def attrs(self) -> dict:
        """What the root says (:func:`group_attrs`), with ``format``."""
        return {"format": self._h5.attrs.get("format"), **self._root}

    def _attrs_of(self, name: str) -> dict:
        return group_attrs(self._group(name))

    @property
    def name(self) -> str:
        return str(self._root["name"])

    @property
    def fps(self) -> float:
        return float(self._root["fps"])

    @property
    def frames(self) -> int:
        return int(self._root["frames"])

    @property
    def content_sha256(self) -> str:
        return str(self._root["content_sha256"])

    @property
    def recorded_payload_sha256(self) -> str:
        return str(self._root["payload_sha256"])

    @property
    def source(self) -> str | None:
        return str(self._root.get("source", "")) or None

    @property
    def metadata(self) -> dict:
        return dict(self._root.get("metadata", {}))

    @property
    def quaternion_storage(self) -> str:
        q = self._h5.get("quaternions")
        return "none" if q is None else str(q.dtype)

    @property
    def angle_unit(self) -> str:
        """The motion's angle unit, from its header (no array is read)."""
        return str(group_attrs(self._group("motion"))["angle_unit"])

    # ---- arrays ------------------------------------------------------------
    def read_motion(self) -> Motion:
        g = self._group("motion")
        a = group_attrs(g)
        layout = tuple((bone, tuple(dofs)) for bone, dofs in a["layout"])
        encoding = str(a["encoding"])
        try:
            if encoding == "decimal":
                values = decode_decimal(g["mantissa"][()], g["exponent"][()],
                                        g["exception_index"][()], g["exception_value"][()])
            elif encoding == "float64":
                values = np.asarray(g["values"][()], dtype=np.float64)
            else:
                raise StoreError(f"unknown motion encoding {encoding!r}", file=self.path)
        except (KeyError, OSError) as exc:
            raise StoreError(f"cannot read /motion: {exc}", file=self.path) from None
        if "extras" in a:
            extras = dict(a["extras"])
        else:  # version 1 kept an AMC's header in attributes of its own
            extras = {"comments": json.loads(a.get("comments", "[]"))}
            if str(a.get("asf_header", "")):
                extras["asf_header"] = str(a["asf_header"])
        return Motion(values=values, layout=layout, angle_unit=str(a["angle_unit"]),
                      first_frame=int(a["first_frame"]), extras=extras)

    def read_quaternions(self) -> np.ndarray | None:
        q = self._h5.get("quaternions")
        return None if q is None else self._read(q)

    def read_translation(self) -> np.ndarray:
        return self._read(self._h5["translation"])

    def _read(self, dataset: h5py.Dataset) -> np.ndarray:
        try:
            return dataset[()]
        except OSError as exc:
            raise StoreError(f"cannot read {dataset.name}: {exc}", file=self.path) from None

    @property
    def skeleton_text(self) -> str:
        g = self._group("skeleton")
        return g["text" if "text" in g else "asf_text"].asstr()[()]

    @property
    def skeleton_sha256(self) -> str:
        a = self._attrs_of("skeleton")
        return str(a["text_sha256"] if "text_sha256" in a else a["asf_sha256"])

    @property
    def skeleton_format(self) -> str:
        return str(self._attrs_of("skeleton").get("format", "asf"))

    @property
    def source_format(self) -> str:
        return str(self._root.get("source_format", "amc"))

    @property
    def read_options(self) -> dict:
        return dict(self._attrs_of("skeleton").get("options", {}))

    @property
    def skeleton_name(self) -> str:
        return str(self._attrs_of("skeleton")["name"])

    @property
    def joint_names(self) -> tuple[str, ...]:
        g = self._group("skeleton")
        return tuple(g["joint_names" if "joint_names" in g else "bone_names"].asstr()[()])

    bone_names = joint_names

    def read_skeleton(self) -> Skeleton:
        """The skeleton, rebuilt from its stored text by its format's own reader."""
        fmt = format_named(_MOTION_FORMAT.get(self.skeleton_format, self.skeleton_format))
        return fmt.skeleton_from_text(self.skeleton_text, name=self.skeleton_name,
                                      **self.read_options)

    def compute_payload_sha256(self, motion: Motion | None = None) -> str:
        motion = motion or self.read_motion()
        text = self.skeleton_text
        header = _payload_header(self.version, self.fps, motion, self.metadata,
                                 self.joint_names, sha256_text(text), self.quaternion_storage,
                                 self.skeleton_format, self.read_options)
        return payload_sha256(header, motion.values, self.read_quaternions(),
                              self.read_translation(), text)

    def verify(self, motion: Motion | None = None) -> None:
        """Raise :class:`IntegrityError` unless the arrays match the recorded hash."""
        if self.compute_payload_sha256(motion) != self.recorded_payload_sha256:
            raise IntegrityError("the arrays do not match the payload hash recorded in the file",
                                 file=self.path, clip=self.name)

    def to_clip(self, skeleton: Skeleton | None = None, verify: bool = True) -> Clip:
        """The clip, exactly as ingested. Its quaternions and translation are those
        stored, when stored as float64 (the same numbers the kinematics gives)."""
        motion = self.read_motion()
        if verify:
            self.verify(motion)
        skeleton = skeleton or self.read_skeleton()
        clip = Clip(self.name, skeleton, motion, self.fps, self.source, self.metadata)
        if self.quaternion_storage == "float64":
            clip.__dict__["quaternions"] = self.read_quaternions()  # the cached_property
            clip.__dict__["translation"] = self.read_translation()
        return clip

    # ---- the stored spectrum ---------------------------------------------------
    @property
    def has_spectra(self) -> bool:
        return "spectra" in self._h5

    def read_spectra(self, verify: bool = True) -> StoredSpectra | None:
        """The stored spectrum (None in a file without one: version 1 and 2);
        ``verify`` checks its arrays against the hash it records (IntegrityError)."""
        group = self._h5.get("spectra")
        if group is None:
            return None
        a = group_attrs(group)
        known = SpectraParams.__dataclass_fields__
        params = SpectraParams(**{k: v for k, v in a["params"].items() if k in known})
        coding = a.get("coding", {})        # format 5: coded arrays (bmsdb.store.planar)
        try:
            arrays = {name: _decode_spectra_array(self._read(group[name]), coding.get(name))
                      for name in ("frames", "band/z", "band/zs", "coarse/z_mean",
                                   "coarse/zs_mean", "coarse/z_min", "coarse/zs_min")}
        except (KeyError, TypeError, ValueError) as exc:
            raise StoreError(f"cannot read /spectra: {exc}", file=self.path) from None
        spectra = StoredSpectra(arrays["frames"], arrays["band/z"], arrays["band/zs"],
                                int(a["block"]), arrays["coarse/z_mean"],
                                arrays["coarse/zs_mean"], arrays["coarse/z_min"],
                                arrays["coarse/zs_min"], float(a["fps"]), int(a["clip_frames"]),
                                tuple(a["joint_names"]), params)
        if verify and spectra_sha256(spectra) != str(a.get("codes_sha256", "")):
            raise IntegrityError("the stored spectrum does not match the hash recorded with it",
                                 file=self.path, clip=self.name)
        return spectra

    # ---- derived data --------------------------------------------------------
    def derived(self, kind: str, params: dict) -> dict[str, np.ndarray] | None:
        entry = self._h5.get(f"derived/{_check_kind(kind)}/{derived_key(params)}")
        if entry is None:
            return None
        check_format_version(entry, self.path)
        if entry.attrs.get("params") != canonical_params(params):
            return None  # a hash collision, in theory
        return {name: self._read(ds) for name, ds in entry.items()}

    def derived_entries(self) -> list[dict]:
        out = []
        for kind, group in self._group("derived").items():
            for key, entry in group.items():
                out.append({"kind": kind, "key": key,
                            "params": json.loads(entry.attrs.get("params", "{}")),
                            "arrays": sorted(entry)})
        return out


def check_format_version(group, path) -> int:
    return check_version(FORMAT, group.attrs.get("format_version"), path, f"group {group.name}")


def read_stored_spectra(path, verify: bool = True) -> StoredSpectra | None:
    """The stored spectrum of the clip file at ``path`` (None when it has none)."""
    with ClipFile(path) as f:
        return f.read_spectra(verify=verify)


def read_clip_file(path, verify: bool = True) -> Clip:
    with ClipFile(path) as f:
        return f.to_clip(verify=verify)


# ---- derived data: copy on write --------------------------------------------
def canonical_params(params: dict) -> str:
    """The parameters as canonical JSON: the identity of a derived entry."""
    if not isinstance(params, dict):
        raise ParameterError("derived-data parameters must be a dict")
    try:
        return json.dumps(to_plain(params), sort_keys=True, separators=(",", ":"),
                          allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"derived-data parameters must be plain JSON data: {exc}") from None


def derived_key(params: dict) -> str:
    return hashlib.sha256(canonical_params(params).encode()).hexdigest()[:20]


def put_derived(path, temp_path, kind: str, params: dict, arrays: dict) -> None:
    """Store ``arrays`` as the derived entry (kind, params) of the clip file at
    ``path``, replacing an entry with the same parameters. Copy on write: the new
    file is built at ``temp_path`` and renamed over the old one. The caller
    serializes writers of one file."""
    kind = _check_kind(kind)
    key = derived_key(params)
    arrays = _check_arrays(arrays)

    def add(out: h5py.File) -> None:
        entry = out.require_group(f"derived/{kind}").create_group(key)
        out[f"derived/{kind}"].attrs["format_version"] = FORMAT_VERSION
        entry.attrs.update({"format_version": FORMAT_VERSION, "kind": kind,
                            "params": canonical_params(params)})
        for name, array in arrays.items():
            _dataset(entry, name, array)

    _rewrite(path, temp_path, f"/derived/{kind}/{key}", add, "derived data")


def put_spectra(path, temp_path, spectra: StoredSpectra) -> None:
    """Store ``spectra`` as the clip file's ``/spectra``, replacing what is there
    (copy on write, as :func:`put_derived`; the caller serializes writers)."""
    _rewrite(path, temp_path, "/spectra", lambda out: _write_spectra(out, spectra),
             "the stored spectrum")


def _rewrite(path, temp_path, skip: str, add, what: str) -> None:
    """Copy on write: the clip file at ``path`` without ``skip``, plus what
    ``add(out)`` writes, built at ``temp_path`` and renamed over it."""
    path, temp_path = os.fspath(path), os.fspath(temp_path)
    with ClipFile(path) as source:  # checks the versions before anything is written
        try:
            with _in_memory_file() as out:
                _copy_except(source._h5, out, skip=skip)
                add(out)
                image = _file_image(out)
            write_file_bytes(temp_path, image)
        except OSError as exc:
            _unlink(temp_path)
            raise StoreError(f"cannot write {what}: {exc}", file=path) from None
        except BaseException:
            _unlink(temp_path)
            raise
    publish(temp_path, path)


def _copy_except(source: h5py.Group, target: h5py.Group, skip: str) -> None:
    """Copy a file's tree (raw chunks, no recompression) leaving out one group;
    rebuilding the file each time also gives back the space of replaced entries."""
    target.attrs.update(dict(source.attrs))
    for name, obj in source.items():
        if obj.name == skip:
            continue
        if isinstance(obj, h5py.Group) and skip.startswith(obj.name + "/"):
            group = target.create_group(name, track_order=True)
            _copy_except(obj, group, skip)
        else:
            source.copy(obj, target, name=name)


def _check_kind(kind: str) -> str:
    if not isinstance(kind, str) or not _KIND.match(kind):
        raise ParameterError(f"derived-data kind {kind!r} must be a short name of letters, "
                             "digits, '_', '-' or '.'")
    return kind


def _check_arrays(arrays: dict) -> dict[str, np.ndarray]:
    if not isinstance(arrays, dict) or not arrays:
        raise ParameterError("derived data needs a dict of one or more named arrays")
    out = {}
    for name, value in arrays.items():
        if not isinstance(name, str) or not _ARRAY_NAME.match(name):
            raise ParameterError(f"derived array name {name!r} must be a short plain name")
        array = np.asarray(value)
        if array.dtype.kind not in "biuf":
            raise ParameterError(f"derived array {name!r} must be numeric or boolean, "
                                 f"not {array.dtype}")
        out[name] = array
    return out


def _unlink(path) -> None:
    try:
        os.unlink(path)
    except FileNotFoundError:
        pass


def _json(value) -> str:
    return json.dumps(to_plain(value), sort_keys=True, ensure_ascii=False, allow_nan=False)


def get_derived_from(path, kind: str, params: dict) -> dict[str, np.ndarray] | None:
    """The arrays of a derived entry of the clip file at ``path``, or None."""
    with ClipFile(path) as f:
        return f.derived(kind, params)
