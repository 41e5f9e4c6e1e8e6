"""``check`` for the stored spectra (``/spectra`` of each clip file).

==================  ===============================================  ==========================
kind                meaning                                          repair
==================  ===============================================  ==========================
``missing-spectra`` the clip file has no stored spectrum (written    computed and stored
                    before clip format 3, or its write failed)
``damaged-spectra`` the stored arrays cannot be read or do not       recomputed and replaced
                    match the hash recorded with them
``stale-spectra``   recomputed from the states (for a sample of      recomputed and replaced
                    clips) it differs by more than one code
==================  ===============================================  ==========================

Presence and hash are checked for every clip (reading the arrays, no arithmetic);
the recomputation, O(M · W · J) per clip, for at most :data:`SAMPLE` clips spread
evenly over the catalogue.
"""
from __future__ import annotations

import numpy as np

from ..errors import BmsdbError, StoreError
from ..spectra.stored import clip_stored_spectra, spectra_difference_deg
from .check import CheckReport, Problem
from .hdf5 import ClipFile, put_spectra

#: Clips whose stored spectrum a check recomputes and compares.
SAMPLE = 8


def sample_rows(rows: list, count: int = SAMPLE) -> list:
    """At most ``count`` of rows, spread evenly from first to last."""
    if len(rows) <= count:
        return list(rows)
    return [rows[k] for k in np.unique(np.rint(np.linspace(0, len(rows) - 1, count)).astype(int))]


def _inspect(archive, path, row, recompute: bool):
    """What is wrong with a clip file's stored spectrum: (kind, detail) or None,
    and the recomputation when one was made (repair reuses it)."""
    try:
        with ClipFile(path) as f:
            stored = f.read_spectra()
    except StoreError as exc:   # IntegrityError included: the arrays fail their hash
        return ("damaged-spectra", f"the stored spectrum is damaged: {exc.message}"), None
    if stored is None:
        return ("missing-spectra", "the clip file has no stored spectrum"), None
    if not recompute:
        return None, None
    try:
        computed = clip_stored_spectra(archive.load_clip(row.name))
    except (BmsdbError, OSError):
        return None, None                  # the clip itself is unreadable: reported elsewhere
    worst = spectra_difference_deg(stored, computed)
    if worst <= stored.params.coarse_step_deg:   # a code either way where a value sits on an edge
        return None, computed
    return ("stale-spectra", f"the stored spectrum differs from the states' by up to "
            f"{worst:.3g}° (allowed {stored.params.coarse_step_deg:g}°)"), computed


def check_stored_spectra(archive, rows: list, report: CheckReport, repair: bool,
                         sample: int = SAMPLE) -> None:
    """Add the stored-spectrum problems of the catalogue's ``rows`` to ``report``;
    with ``repair`` (the caller holds the archive's write and derived locks),
    compute each one anew from the clip's states and store it."""
    chosen = {row.id for row in sample_rows(rows, sample)}
    reported = {p.path for p in report.problems   # a missing or unreadable file, said once
                if p.kind in ("missing-file", "unreadable", "mismatch")}
    for row in rows:
        path = archive.folder.path_of(row.h5_path)
        if row.h5_path in reported or not path.is_file():
            continue
        found, computed = _inspect(archive, path, row, row.id in chosen)
        if found is None:
            continue
        problem = Problem(found[0], row.h5_path, found[1], clip=row.name)
        if repair:
            try:
                computed = computed or clip_stored_spectra(archive.load_clip(row.name))
                put_spectra(path, archive.folder.new_temp_path("spectra"), computed)
                problem.action = "computed the spectrum from the states and stored it"
            except (BmsdbError, OSError) as exc:
                problem.detail += f"; could not compute it: {exc}"
        report.problems.append(problem)
