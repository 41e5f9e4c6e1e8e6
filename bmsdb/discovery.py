"""Discovery: the phrases that recur across the whole archive — plain, mirrored,
reversed, re-timed — as families (``bmsdb discover``).

Every clip is compared with every clip and with itself (:mod:`bmsdb.recurrence`,
on the pose index's rows, the footing every rig shares); the matches are chained
into families (:mod:`bmsdb.families`). The work is split into blocks of ordered
clip pairs, run in this process, on a Dask LocalCluster of N workers, or on a
running Dask scheduler; blocks are independent and their matches are put in
one canonical order, so the families never depend on the split.

The match table is kept (``discovery/matches.npz``) with the parameters, so an
ingest compares only the new clips with the rest, and a removal only drops the
clip's matches; the families are then formed again from the whole table, which
gives exactly what discovery from scratch gives.
"""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from itertools import islice

import numpy as np

from .errors import ParameterError, StoreError
from .families import MatchTable, form_families, refine_families
from .motifs import analysis_frames
from .poses import ANALYSIS_FPS
from .query import parse_tempo, tempo_grid
from .recurrence import (RELATION_NAMES, RecurrenceParams, pair_matches, pruning_basis,
                         relation_name, summarise_clip)
from .spectra.metrics import equivalent_angle
from .store import family_rows, match_file

#: on Dask, each block is about this share of the work not yet handed out, per
#: worker (guided self-scheduling: blocks shrink as the work runs out, so the last
#: ones are small and no worker waits long on another at the end) ...
GUIDED_SHARE = 0.5
#: ... and no smaller than this share of the whole, per worker
SMALLEST_BLOCK = 1 / 64

#: the rate windows are matched at by default (Hz): a ninth of the window pairs of
#: 30 Hz, paths a third as long and 6 tempos instead of 15 for 0.8-1.25; members'
#: bounds are then set at 30 Hz (:func:`bmsdb.families.refine_families`). 15 Hz
#: keeps closer to 30 Hz's families but costs about 1.8 times as much (README)
DEFAULT_RATE = 10.0


@dataclass(frozen=True)
class DiscoveryParams:
    """What ``bmsdb discover`` looks for (its options). ``rate``: windows are matched
    on every (30 Hz / rate)-th row of the pose index (the match table's rows are
    at this rate); the families' members are then set at the full 30 Hz."""

    relations: tuple[str, ...] = RELATION_NAMES
    tempo: tuple[float, float] = (0.8, 1.25)
    min_length: float = 1.0
    max_deg: float = 15.0
    rate: float = DEFAULT_RATE

    def __post_init__(self):
        if not (0.2 <= self.min_length <= 30):
            raise ParameterError(f"minimum length must be between 0.2 and 30 seconds, got {self.min_length}")
        step = ANALYSIS_FPS / self.rate if self.rate > 0 else 0.0
        if not (step >= 1 and abs(step - round(step)) < 1e-9):
            raise ParameterError(f"the matching rate must be {ANALYSIS_FPS:g} Hz divided by a whole "
                                 f"number (30, 15, 10, ...), got {self.rate:g}")
        if np.floor(self.min_length * self.rate) + 1 < 4:
            raise ParameterError(f"at {self.rate:g} Hz a phrase needs at least "
                                 f"{3 / self.rate:.2g} s (--min-length); match at a higher "
                                 "rate (--rate 30) for shorter ones")
        self.recurrence()   # checks the rest

    @property
    def step(self) -> int:
        """Pose-index rows from one matched row to the next."""
        return int(round(ANALYSIS_FPS / self.rate))

    @property
    def full_window(self) -> int:
        """The window in pose-index rows (30 Hz), where members' bounds are set."""
        return int(np.floor(self.min_length * ANALYSIS_FPS)) + 1

    @classmethod
    def from_options(cls, relations=None, tempo: str | None = None, min_length: float = 1.0,
                     max_deg: float = 15.0, rate: float = None) -> "DiscoveryParams":
        from .recurrence import parse_relations
        rel = parse_relations(relations) if isinstance(relations, (str, type(None))) else tuple(relations)
        low_high = parse_tempo(tempo) if isinstance(tempo, str) else (tempo or (0.8, 1.25))
        return cls(rel, (float(low_high[0]), float(low_high[1])), float(min_length), float(max_deg),
                   float(DEFAULT_RATE if rate is None else rate))

    @classmethod
    def from_dict(cls, d: dict) -> "DiscoveryParams":
        # runs stored before the rate was a parameter (match table format 1) matched at 30 Hz
        return cls(tuple(d["relations"]), tuple(d["tempo"]), float(d["min_length"]), float(d["max_deg"]),
                   float(d.get("rate", ANALYSIS_FPS)))

    def to_dict(self) -> dict:
        d = asdict(self)
        d["relations"], d["tempo"] = list(self.relations), list(self.tempo)
        return d

    def recurrence(self) -> RecurrenceParams:
        window = int(np.floor(self.min_length * self.rate)) + 1
        return RecurrenceParams(window=window,
                                tempos=tempo_grid(*self.tempo, self.min_length, rate=self.rate),
                                relations=self.relations, max_deg=self.max_deg)

    def matched_states(self, states: dict[int, np.ndarray]) -> dict[int, np.ndarray]:
        """The rows windows are matched on: every ``step``-th pose-index row."""
        return {c: s[::self.step] for c, s in states.items()}


def families_of(table: MatchTable, states: dict[int, np.ndarray], twins,
                params: DiscoveryParams, progress=None):
    """The families of a match table found with ``params``, their members' rows at
    the pose index's 30 Hz. states: {clip id: (N, J, 4)} at 30 Hz."""
    rp = params.recurrence()
    families = form_families(table, params.matched_states(states), twins, rp.window, rp.limit,
                             progress)
    if params.step == 1:
        return families
    tempo_step = rp.tempos[1] / rp.tempos[0] if len(rp.tempos) > 1 else 1.0
    return refine_families(families, params.step, states, twins, params.full_window, rp.limit,
                           tempo_step)


# ---- the distributed part -------------------------------------------------------
def _one_blas_thread():
    """BLAS at one thread while discovery runs: its products are many and small,
    and with OpenBLAS's threads (busy-waiting between calls) the shared clips took
    52 s instead of 7.7 s on 2 loaded cores; on Dask each worker is one thread already."""
    from threadpoolctl import threadpool_limits
    return threadpool_limits(limits=1, user_api="blas")


def _summarise_chunk(states: dict, twins, params, basis) -> dict:
    """The summaries of a chunk of clips ({clip id: states} -> {clip id: summary}):
    one Dask task for many clips, as one task per clip cost more in scheduling
    than the summaries (674 clips: 9.5 s of wall on 2 workers for 8.6 CPU-s)."""
    with _one_blas_thread():
        return {c: summarise_clip(s, twins, params, basis) for c, s in states.items()}


def run_block(pairs, states: dict, summaries: dict, twins, params: RecurrenceParams):
    """The matches of a block of ordered clip pairs: (MatchTable, pairs, scanned)."""
    with _one_blas_thread():
        return _run_block(pairs, states, summaries, twins, params)


def _run_chunked_block(pairs, state_chunks: list, summary_chunks: list, twins, params):
    """run_block on the chunks the states were scattered in and the summaries made in."""
    states = {c: s for chunk in state_chunks for c, s in chunk.items()}
    summaries = {c: s for chunk in summary_chunks for c, s in chunk.items()}
    return run_block(pairs, states, summaries, twins, params)


def _run_block(pairs, states, summaries, twins, params, on_pair=None):
    """The block's table, sorted a query clip at a time (pairs sorted by query clip
    then sort small pieces, and the pieces do not interleave: no sort of the whole)."""
    pieces, tables, total, scanned = [], [], 0, 0
    for k, (a, b) in enumerate(pairs):
        if tables and a != pairs[k - 1][0]:
            pieces.append(MatchTable.concat(tables))
            tables = []
        m = pair_matches(states[a], summaries[a], states[b], summaries[b], twins, params, a == b)
        total += m.pairs
        scanned += m.scanned
        n = len(m)
        tables.append(MatchTable(np.full(n, a, np.int64), m.window_row, np.full(n, b, np.int64),
                                 m.place_row, m.span, m.relation, m.tempo, m.distance))
        if on_pair is not None:
            on_pair(a, b)
    pieces.append(MatchTable.concat(tables))
    return MatchTable.concat(pieces), total, scanned


def query_blocks(pairs: list[tuple[int, int]], sizes: dict[int, int], workers: int) -> list[list]:
    """Ordered clip pairs in blocks of whole query clips (a clip's pairs all in one
    block, so the blocks' tables do not interleave and join without a sort), the
    costliest query clips first, each block about ``GUIDED_SHARE`` / ``workers`` of
    the cost (rows × rows) not yet in a block and no less than ``SMALLEST_BLOCK`` /
    ``workers`` of the whole: big blocks first, small ones last. Each block's pairs
    are sorted."""
    groups: dict[int, list] = {}
    for p in sorted(pairs):
        groups.setdefault(p[0], []).append(p)
    cost = {a: sum(sizes[a] * sizes[b] for _, b in ps) for a, ps in groups.items()}
    total = sum(cost.values())
    left, blocks, block, got = total, [], [], 0
    for a in sorted(groups, key=lambda a: (-cost[a], a)):
        block.append(a)
        got += cost[a]
        if got >= max(left * GUIDED_SHARE, total * SMALLEST_BLOCK) / max(1, workers):
            blocks.append(block)
            left -= got
            block, got = [], 0
    if block:
        blocks.append(block)
    return [[p for a in sorted(b) for p in groups[a]] for b in blocks]


def _row_chunks(clips, sizes: dict[int, int], count: int) -> list[list[int]]:
    """Clips in ``count`` chunks of about equal rows (longest first, each to the
    chunk with fewest so far), each chunk sorted."""
    chunks = [[] for _ in range(max(1, min(count, len(clips))))]
    rows = [0] * len(chunks)
    for c in sorted(clips, key=lambda c: (-sizes[c], c)):
        k = int(np.argmin(rows))
        chunks[k].append(c)
        rows[k] += sizes[c]
    return [sorted(chunk) for chunk in chunks if chunk]


def compute_matches(states: dict[int, np.ndarray], twins, params: RecurrenceParams, pairs,
                    *, workers: int = 1, scheduler: str | None = None, progress=None):
    """The match table of the given ordered clip pairs, and (pairs, scanned) counts.
    One worker and no scheduler: in this process; else on Dask."""
    if workers < 1:
        raise ParameterError(f"workers must be at least 1, got {workers}")
    pairs = sorted(pairs)
    needed = sorted({c for p in pairs for c in p})
    sizes = {c: states[c].shape[0] for c in needed}
    if not pairs:
        return MatchTable.empty(), 0, 0
    with _one_blas_thread():
        basis = pruning_basis((states[c] for c in needed), twins, params.basis_dims)
        if workers == 1 and scheduler is None:
            return _in_process(states, twins, params, basis, pairs, needed, progress)
    return _on_dask(states, twins, params, basis, pairs, needed, sizes, workers, scheduler, progress)


def local_cluster(workers: int):
    """A Dask LocalCluster of single-threaded worker processes, as discovery runs it."""
    import logging

    import dask
    from dask.distributed import LocalCluster
    # Dask starts workers with MALLOC_TRIM_THRESHOLD_ low, which returns every freed
    # block to the system: the scan's per-pair buffers then cost page faults
    # (measured: 13 s of system time in a 34 s run); glibc's default here
    environ = dict(dask.config.get("distributed.nanny.pre-spawn-environ", {}))
    environ.pop("MALLOC_TRIM_THRESHOLD_", None)
    # forked workers start with the modules this process has imported (and the
    # kernels it has loaded): spawned ones took 2.5 s (quiet machine) to 10 s (loaded)
    # to start and then imported bmsdb and loaded numba's cache each, which on small
    # archives was most of the run
    # and Dask's own periodic work made less frequent: its statistical profiler (a
    # stack sample every 10 ms), the event loops' 20 ms health check, the system
    # monitor and the memory monitors cost an idle 2-worker cluster 14 % of a core
    # (5.7 % in this process, 4 % in each worker), 1.6 % with these; no dashboard
    # shows them here, and the memory limits are still watched every second
    with dask.config.set({"distributed.nanny.pre-spawn-environ": environ,
                          "distributed.worker.multiprocessing-method": "fork",
                          "distributed.worker.profile.enabled": False,
                          "distributed.admin.tick.interval": "1s",
                          "distributed.admin.system-monitor.interval": "5s",
                          "distributed.worker.memory.monitor-interval": "1s"}):
        return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                            dashboard_address=None, silence_logs=logging.ERROR)


def _in_process(states, twins, params, basis, pairs, needed, progress):
    summaries = {}
    for k, c in enumerate(needed):
        summaries[c] = summarise_clip(states[c], twins, params, basis)
        _report(progress, k + 1, len(needed) + len(pairs), "summaries")
    done = [len(needed)]

    def on_pair(a, b):
        done[0] += 1
        _report(progress, done[0], len(needed) + len(pairs), f"{a}×{b}")
    return _run_block(pairs, states, summaries, twins, params, on_pair)


def _on_dask(states, twins, params, basis, pairs, needed, sizes, workers, scheduler, progress):
    from dask.distributed import Client, as_completed
    cluster = None
    try:
        if scheduler is None:
            cluster = local_cluster(workers)
            client = Client(cluster)
        else:
            client = Client(scheduler, timeout=30)
    except OSError as exc:
        raise StoreError(f"cannot reach the Dask scheduler {scheduler or '(local)'}: {exc}") from None
    try:
        info = client.scheduler_info().get("workers", {})
        n_workers = max(1, sum(int(w.get("nthreads", 1)) for w in info.values()) or workers)
        # the states in one scatter (one call per clip cost the driver 12 s for 674
        # clips), in chunks of about equal rows, one summary task per chunk
        chunks = _row_chunks(needed, sizes, 2 * n_workers)
        chunk_of = {c: k for k, chunk in enumerate(chunks) for c in chunk}
        state_chunks = client.scatter([{c: states[c] for c in chunk} for chunk in chunks])
        summary_chunks = [client.submit(_summarise_chunk, f, twins, params, basis, pure=False)
                          for f in state_chunks]
        blocks = query_blocks(pairs, sizes, n_workers)

        def submit(block):
            used = sorted({chunk_of[c] for p in block for c in p})
            return client.submit(_run_chunked_block, block, [state_chunks[k] for k in used],
                                 [summary_chunks[k] for k in used], twins, params, pure=False)
        # one block per worker thread at a time, biggest first, the next handed out
        # as one ends (before its result is fetched, so the worker hardly waits): a
        # block queued behind a long one on a busy worker cannot leave another idle
        waiting = iter(blocks)
        running = as_completed([submit(b) for b in islice(waiting, n_workers)])
        tables, total, scanned = [], 0, 0
        for k, future in enumerate(running):
            following = next(waiting, None)
            if following is not None:
                running.add(submit(following))
            t, n, s = future.result()
            tables.append(t)
            total, scanned = total + n, scanned + s
            _report(progress, k + 1, len(blocks), "blocks")
        return MatchTable.concat(tables), total, scanned
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _report(progress, done, total, item=""):
    if progress is not None:
        progress(done, total, item)


# ---- the archive's families ---------------------------------------------------------
def _index_states(index) -> tuple[dict[int, np.ndarray], dict]:
    entries = dict(index.entries)
    return {cid: np.asarray(index.clip_states(cid)) for cid in entries}, entries


def _frames(entry, rows_start: int, rows_end: int) -> tuple[int, int]:
    idx = analysis_frames(entry.frames, entry.fps, ANALYSIS_FPS)
    return int(idx[rows_start]), int(idx[min(rows_end, idx.size) - 1]) + 1


def _family_documents(families, entries) -> list[dict]:
    out = []
    for fam in families:
        seed = fam.seed
        entry = entries[seed.clip]
        start, end = _frames(entry, seed.start, seed.end)
        members = []
        for m in fam.members:
            s, e = _frames(entries[m.clip], m.start, m.end)
            members.append({"clip_id": m.clip, "start": s, "end": e,
                            "relation": relation_name(m.relation), "tempo": m.tempo,
                            "distance_deg": float(equivalent_angle(m.distance))})
        out.append({"length_s": (end - start) / entry.fps, "members": members})
    return out


def discover(archive, params: DiscoveryParams | None = None, *, incremental: bool = False,
             workers: int = 1, scheduler: str | None = None, progress=None) -> dict:
    """Find the archive's families and store them (replacing the last run's).
    ``incremental``: compare only clips the stored match table lacks with the
    rest (the parameters must be those it was found with). Returns the run's figures."""
    t0 = time.perf_counter()
    index = archive.open_pose_index()
    states, entries = _index_states(index)
    stored = match_file.read_matches(archive.root) if incremental else None
    if incremental and stored is not None:
        stored_params = DiscoveryParams.from_dict(stored[1])
        if params is not None and params != stored_params:
            raise ParameterError("the stored matches were found with other parameters "
                                 f"({stored_params.to_dict()}); run discover without --incremental")
        params = stored_params
    params = params or DiscoveryParams()
    rp = params.recurrence()
    ids = sorted(states)
    if stored is not None:
        arrays = stored[0]
        known = set(arrays.get("clips", np.zeros(0, np.int64)).tolist()) & set(ids)
        old = MatchTable(*(arrays[f] for f in MatchTable.FIELDS)).without_clips(
            set(arrays.get("clips", np.zeros(0)).tolist()) - known)
        new = [c for c in ids if c not in known]
        pairs = [(a, b) for a in ids for b in ids if a in new or b in new]
    else:
        old, pairs = MatchTable.empty(), [(a, b) for a in ids for b in ids]
    found, total, scanned = compute_matches(params.matched_states(states), index.twins, rp, pairs,
                                            workers=workers, scheduler=scheduler, progress=progress)
    table = MatchTable.concat([old, found])
    families = families_of(table, states, index.twins, params)
    documents = _family_documents(families, entries)
    figures = {"clips": len(ids), "rows": int(sum(s.shape[0] for s in states.values())),
               "rate": params.rate,
               "pairs_compared": len(pairs), "window_pairs": total,
               "pruned": round(1.0 - scanned / total, 4) if total else 0.0,
               "matches": len(table), "workers": workers if scheduler is None else None,
               "scheduler": scheduler, "families": len(documents),
               "seconds": round(time.perf_counter() - t0, 3)}
    _store(archive, table, ids, params, figures, documents)
    return figures


def _store(archive, table, ids, params, figures, documents) -> None:
    """The match table and the families together: the table under a temporary
    name, the catalogue committed, then the table renamed into place."""
    arrays = {**table.as_arrays(), "clips": np.asarray(ids, dtype=np.int64)}
    temp = match_file.write_matches(archive.root, arrays, params.to_dict())
    try:
        with archive.catalogue.session() as session:
            family_rows.replace_families(session, params.to_dict(), figures, documents)
            session.commit()
    except BaseException:
        temp.unlink(missing_ok=True)
        raise
    match_file.commit_matches(archive.root, temp)


def keep_families_current(archive) -> str | None:
    """After an ingest or a removal: when families exist, bring them up to date
    (new clips compared with the rest, removed clips' matches dropped). Returns
    None when there are no families, else 'updated'."""
    if not match_file.match_path(archive.root).exists():
        return None
    discover(archive, incremental=True)
    return "updated"


def family_list(archive, min_members: int = 2, relation: str | None = None,
                clip: str | None = None) -> list[dict]:
    if relation is not None and relation not in RELATION_NAMES:
        raise ParameterError(f"unknown relation {relation!r}; choose from {', '.join(RELATION_NAMES)}")
    with archive.catalogue.session() as session:
        return family_rows.list_families(session, min_members, relation, clip)


def family(archive, family_id: int) -> dict:
    with archive.catalogue.session() as session:
        found = family_rows.get_family(session, family_id)
    if found is None:
        raise ParameterError(f"no family {family_id}; 'bmsdb families ls' lists them")
    return found


def last_run(archive) -> dict | None:
    with archive.catalogue.session() as session:
        run = family_rows.last_run(session)
        return None if run is None else {"parameters": run.parameters, "figures": run.figures,
                                         "created_at": run.created_at.isoformat()}
