"""The part files of a chunked sweep: their schema, their merge and their verification (the trust boundary).

A part file is what ``flatdesign sweep --chunk i/n --output FILE`` writes:
a :meth:`~flatdesign.simulation.sweeps.run.SweepResult.to_dict` with its
per-run records. :func:`load_part` reads one (a regular file of at most
:data:`~flatdesign.files.PART_FILE_MAX_BYTES` of strict JSON),
:func:`merge_chunks` checks every part against the schema (strict types:
booleans are booleans, integers integers, metrics finite numbers or null
where a metric can be undefined; a record has exactly the keys
:data:`CHUNK_RECORD_KEYS`) and against each other (fingerprint, seed, run
count, every run exactly once), and gives the statistics of the whole
sweep.

Trust model: a part file is data from whoever wrote it. The checks find
parts that are malformed or inconsistent; the fingerprint says which design
and spec a part *claims*, it is not a signature. ``verify`` replays runs
(:func:`verify_indices`, drawn from the seed) in the accurate simulator and
refuses any record whose draws or metrics the design does not reproduce
(:data:`VERIFY_RTOL`): it detects inconsistency in the runs it replays, it
does not authenticate the others.
"""

from __future__ import annotations

import math
import sys

import numpy as np

from flatdesign import files, jsonio
from flatdesign.errors import ParameterError, ParameterTypeError, describe
from flatdesign.jsonio import json_ready
from flatdesign.limits import MAX_RUNS, SEED_MAX
from flatdesign.simulation.metrics import LIMIT_METRICS, METRIC_NAMES, simulation_metrics
from flatdesign.simulation.sweeps.records import (
    FRACTION_METRICS,
    NULLABLE_METRICS,
    STAT_METRICS,
    looks_like_records,
    summarize,
)
from flatdesign.simulation.sweeps.sampling import base_design, design_fingerprint, replay, sample_run
from flatdesign.simulation.sweeps.spec import SPREADS, SweepSpec
from flatdesign.validation import check_int

__all__ = ["load_part", "merge_chunks", "verify_indices", "verify_record", "RECORD_DRAWS", "CHUNK_RECORD_KEYS",
           "LIST_METRICS", "VERIFY_RTOL", "VERIFY_ATOL", "VERIFY_SPAWN_KEY"]


def load_part(path):
    """The strict JSON of the part file ``path`` (its structure is checked by :func:`merge_chunks`).

    A records file of ``sweep --records`` given instead is one line saying so.
    """
    try:
        text = files.read_text(path, "merge", files.PART_FILE_MAX_BYTES)
    except ParameterError:
        if looks_like_records(path):  # binary after its header: read_text would only say "not UTF-8"
            raise ParameterError(f"merge: {path}: expected a JSON part file of 'sweep --chunk I/N --output FILE', "
                                 f"got a records file of 'sweep --records' (continue it with --resume {path})") from None
        raise
    return jsonio.loads(text, f"merge: {path}")


def _json_kind(value) -> str:
    """How a JSON value reads in a message: 'a list', 'a string', ... (no quoting of the value)."""
    if value is None:
        return "null"
    for types, text in ((bool, "a boolean"), (dict, "an object"), (list, "a list"), (str, "a string"),
                        (int, "an integer"), (float, "a number")):
        if isinstance(value, types):
            return text
    return f"a {type(value).__name__}"


def _is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _got(value) -> str:
    """A value in a message: numbers as they are, anything else by its kind."""
    if _is_int(value) and abs(value) < 10**30:
        return str(value)
    if isinstance(value, float):
        return repr(value)  # nan / inf when a Python caller passes them
    return _json_kind(value)


#: The random draws a run record carries (see :class:`RunSample`), checked by ``--verify``.
RECORD_DRAWS = ("initial_state", "plant", "noise_seed", "disturbance_seed")
#: Every key of a per-run record in a chunk file, no other (see ``_Runner.run``).
CHUNK_RECORD_KEYS = ("index",) + RECORD_DRAWS + ("diverged",) + METRIC_NAMES + LIMIT_METRICS
#: The keys of each entry of a record's ``monitored_limits``.
MONITORED_KEYS = ("name", "range", "min", "max", "fraction", "respected", "first_violation_s")
#: Metrics that are lists (one number per channel or per actuator).
LIST_METRICS = ("max_error_per_channel_m", "peak_actuators", "actuator_limits")
#: Longest state or parameter list a record may carry (far above any plant's).
_MAX_RECORD_LIST = 64
_BOOLEAN_KEYS = ("diverged", "settled", "actuator_limit_respected", "limits_respected")
_SPEC_KEYS = tuple(SPREADS)


def _is_limit(x) -> bool:
    """An entry of ``actuator_limits``: a limit ``L > 0`` or a range ``[low, high]`` (ActuatorRanges.as_json)."""
    if isinstance(x, list):
        return (len(x) == 2 and all(_is_number(b) for b in x) and x[0] <= 0.0 <= x[1] and x[0] < x[1])
    return _is_number(x) and x > 0


def _check_record(rec, pos, total, where) -> int:
    if not isinstance(rec, dict):
        raise ParameterError(f"{where}: records[{pos}]: expected a run record (an object), got {_json_kind(rec)}")
    index = rec.get("index")
    if not _is_int(index):
        raise ParameterError(f"{where}: records[{pos}].index: expected an integer run index, "
                             f"got {'none' if 'index' not in rec else _json_kind(index)}")
    if not 0 <= index < total:
        raise ParameterError(f"{where}: records[{pos}].index: expected a run index in 0..{total - 1}, "
                             f"got {_got(index)}")
    run = f"{where}: record of run {index}"
    missing = [k for k in CHUNK_RECORD_KEYS if k not in rec]
    if missing:
        raise ParameterError(f"{run}: expected the keys {', '.join(CHUNK_RECORD_KEYS[1:])}, "
                             f"got none for {', '.join(missing)}")
    unknown = [str(k)[:40] for k in rec if k not in CHUNK_RECORD_KEYS]
    if unknown:
        raise ParameterError(f"{run}: expected only the keys of a sweep record, got also {', '.join(unknown[:5])}")
    for k in _BOOLEAN_KEYS:
        if not isinstance(rec[k], bool):
            raise ParameterError(f"{run}: {k}: expected a boolean (true or false), got {_json_kind(rec[k])}")
    for k in ("noise_seed", "disturbance_seed"):
        v = rec[k]
        if not _is_int(v) or not 0 <= v <= SEED_MAX:
            raise ParameterError(f"{run}: {k}: expected an integer in 0..2**63-1, got {_got(v)}")
    state = rec["initial_state"]
    if not (isinstance(state, list) and 0 < len(state) <= _MAX_RECORD_LIST and all(_is_number(v) for v in state)):
        raise ParameterError(f"{run}: initial_state: expected a list of finite numbers, got {_got(state)}")
    plant = rec["plant"]
    if not (isinstance(plant, dict) and len(plant) <= _MAX_RECORD_LIST
            and all(isinstance(k, str) and _is_number(v) and v > 0 for k, v in plant.items())):
        raise ParameterError(f"{run}: plant: expected an object of positive finite parameters, got {_got(plant)}")
    for k in LIST_METRICS:
        v = rec[k]
        if k == "actuator_limits":
            if not (isinstance(v, list) and 0 < len(v) <= _MAX_RECORD_LIST and all(_is_limit(x) for x in v)):
                raise ParameterError(f"{run}: {k}: expected a list of limits (each a finite number > 0, or a "
                                     f"range [low, high] with low <= 0 <= high, low < high), got {_got(v)}")
            continue
        ok = isinstance(v, list) and 0 < len(v) <= _MAX_RECORD_LIST and all(
            (x is None and rec["diverged"]) or (_is_number(x) and x >= 0) for x in v)
        if not ok and not (v is None and rec["diverged"]):
            raise ParameterError(f"{run}: {k}: expected a list of finite numbers >= 0, got {_got(v)}")
    _check_monitored(rec["monitored_limits"], rec["diverged"], run)
    for k in STAT_METRICS:
        v = rec[k]
        if v is None:
            if rec["diverged"] or k in NULLABLE_METRICS:
                continue
            raise ParameterError(f"{run}: {k}: expected a finite number (null only in a diverged run), got null")
        if not _is_number(v) or v < 0 or (k in FRACTION_METRICS and v > 1):
            kind = "a number in [0, 1]" if k in FRACTION_METRICS else "a finite number >= 0"
            raise ParameterError(f"{run}: {k}: expected {kind} or null, got {_got(v)}")
    return index


def _check_monitored(limits, diverged, run) -> None:
    """A record's ``monitored_limits``: a list of objects with :data:`MONITORED_KEYS`, numbers where numbers go."""
    if not (isinstance(limits, list) and len(limits) <= _MAX_RECORD_LIST):
        raise ParameterError(f"{run}: monitored_limits: expected a list (one object per monitored limit), "
                             f"got {_got(limits)}")
    for j, m in enumerate(limits):
        where = f"{run}: monitored_limits[{j}]"
        if not (isinstance(m, dict) and set(m) == set(MONITORED_KEYS)):
            raise ParameterError(f"{where}: expected an object with the keys {', '.join(MONITORED_KEYS)}, "
                                 f"got {_got(m)}")
        bounds = m["range"]
        if not (isinstance(m["name"], str) and isinstance(bounds, list) and len(bounds) == 2
                and all(_is_number(b) for b in bounds) and bounds[0] < bounds[1]):
            raise ParameterError(f"{where}: expected a name and a range [low, high] with low < high, "
                                 f"got {_got(m['name'])} and {_got(bounds)}")
        if not isinstance(m["respected"], bool):
            raise ParameterError(f"{where}: respected: expected a boolean, got {_json_kind(m['respected'])}")
        for k in ("min", "max", "fraction", "first_violation_s"):
            v = m[k]
            # null: a diverged run's, a quantity that was never a number, or no violation
            if not (v is None or (_is_number(v) and (k != "fraction" or v >= 0))):
                raise ParameterError(f"{where}: {k}: expected a finite number or null, got {_got(v)}")
        if m["respected"] == (m["first_violation_s"] is not None):
            raise ParameterError(f"{where}: expected first_violation_s null exactly where respected, got "
                                 f"respected {m['respected']} and {_got(m['first_violation_s'])}")


def _check_chunk(chunk, name) -> list:
    """Validate one part (a ``SweepResult.to_dict()``, e.g. read from a file) and return its records.

    Strict: booleans are JSON booleans, integers are integers, metrics are
    finite non-negative numbers (null where :data:`NULLABLE_METRICS` says so,
    or in a diverged run), seeds and counts within their ranges
    (``runs_total <= MAX_RUNS``, checked before anything is allocated), and a
    record has exactly the keys :data:`CHUNK_RECORD_KEYS`.
    """
    where = f"merge: {name}"
    if not isinstance(chunk, dict):
        raise ParameterError(f"{where}: expected a chunk file written by 'sweep --chunk' (a JSON object), "
                             f"got {_json_kind(chunk)}")
    for key, kind, ok in (("fingerprint", "a string of 16 hexadecimal digits",
                           lambda v: isinstance(v, str) and len(v) == 16 and all(c in "0123456789abcdef" for c in v)),
                          ("seed", "an integer in 0..2**63-1", lambda v: _is_int(v) and 0 <= v <= SEED_MAX),
                          ("runs_total", f"an integer in 1..{MAX_RUNS} (MAX_RUNS)",
                           lambda v: _is_int(v) and 1 <= v <= MAX_RUNS)):
        if key not in chunk:
            raise ParameterError(f"{where}: expected a {key} entry (a chunk file written by 'sweep --chunk'), "
                                 "got none")
        if not ok(chunk[key]):
            raise ParameterError(f"{where}: {key}: expected {kind}, got {_got(chunk[key])}")
    for key, kind, ok in (("design", "a string or null", lambda v: v is None or isinstance(v, str)),
                          ("wall_time_s", "a finite number >= 0 or null",
                           lambda v: v is None or (_is_number(v) and v >= 0)),
                          ("spec", "an object", lambda v: isinstance(v, dict))):
        if key in chunk and not ok(chunk[key]):
            raise ParameterError(f"{where}: {key}: expected {kind}, got {_got(chunk[key])}")
    records = chunk.get("records")
    if not isinstance(records, list):
        raise ParameterError(f"{where}: records: expected a list of per-run records (write chunks with --chunk), "
                             f"got {'none' if 'records' not in chunk else _json_kind(records)}")
    total = chunk["runs_total"]
    if len(records) > total:
        raise ParameterError(f"{where}: records: expected at most runs_total = {total} records, got {len(records)}")
    if "runs" in chunk and chunk["runs"] != len(records):
        raise ParameterError(f"{where}: runs: expected the number of records ({len(records)}), "
                             f"got {_got(chunk['runs'])}")
    for pos, rec in enumerate(records):
        _check_record(rec, pos, total, where)
    return records


def _spec_of(chunk, where) -> SweepSpec:
    spec = chunk.get("spec")
    if not isinstance(spec, dict):
        raise ParameterError(f"{where}: spec: expected the sweep's spec (an object), got "
                             f"{'none' if spec is None else _json_kind(spec)}")
    if set(spec) != set(_SPEC_KEYS):
        raise ParameterError(f"{where}: spec: expected the keys {', '.join(_SPEC_KEYS)}, got "
                             f"{', '.join(sorted(str(k)[:40] for k in spec))}")
    values = {k: tuple(v) if isinstance(v, list) else v for k, v in spec.items()}
    try:
        return SweepSpec(**values)
    except (ParameterError, ParameterTypeError) as exc:
        raise ParameterError(f"{where}: {exc}") from None


#: ``--verify`` tolerance: a replayed metric ``a`` and a recorded one ``b`` agree when
#: ``|a - b| <= VERIFY_RTOL * max(|a|, |b|) + VERIFY_ATOL``. The compiled kernel and the accurate
#: simulator agree bit for bit on one machine (to ~1e-12 across compilers), so 1e-9 leaves a
#: thousandfold margin for a genuine part while any edit of a metric beyond its ninth digit is caught.
VERIFY_RTOL = 1e-9
VERIFY_ATOL = 1e-12
#: Spawn key of the generator that picks the runs to verify; run indices are below
#: ``MAX_RUNS < 2**32``, so it is independent of every run's own stream.
VERIFY_SPAWN_KEY = 2**32


def verify_indices(seed: int, runs: int, k: int) -> list:
    """The ``k`` run indices ``--verify k`` replays: a deterministic function of the sweep's ``seed``.

    ``numpy.random.default_rng(SeedSequence(seed, spawn_key=(VERIFY_SPAWN_KEY,))).choice(runs, k,
    replace=False)``, sorted. Anyone can recompute them, so they check consistency, not honesty
    (see :func:`merge_chunks`).

    Examples
    --------
    >>> verify_indices(0, 10, 3) == verify_indices(0, 10, 3)
    True
    >>> len(set(verify_indices(0, 10, 10)))
    10
    """
    seed = check_int("seed", seed, 0, SEED_MAX)
    runs = check_int("runs", runs, 1, MAX_RUNS)
    k = check_int("verify", k, 1, runs)
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(VERIFY_SPAWN_KEY,)))
    return sorted(int(i) for i in rng.choice(runs, size=k, replace=False))


def _close(a, b) -> bool:
    return abs(a - b) <= VERIFY_RTOL * max(abs(a), abs(b)) + VERIFY_ATOL


def verify_record(design, spec, seed, record, where):
    """Replay ``record``'s run in the accurate simulator; raise naming the run and the first key that differs."""
    index = record["index"]
    run = f"{where}: run {index}"
    sample = sample_run(base_design(design, spec), seed, index, spec)
    drawn = {"initial_state": list(sample.initial_state), "plant": dict(sample.plant),
             "noise_seed": sample.noise_seed, "disturbance_seed": sample.disturbance_seed}
    for key, value in drawn.items():
        if record[key] != value:
            raise ParameterError(f"{run}: {key}: expected {value!r} (drawn from seed {seed}), got "
                                 f"{_got(record[key])} in the record: its seed or run index was relabelled")
    _, result = replay(design, seed, index, spec)
    replayed = dict(simulation_metrics(result), diverged=not bool(np.all(np.isfinite(result.state))))
    _verify_monitored(replayed["monitored_limits"], record["monitored_limits"], run)
    for key in ("diverged", "limits_respected") + METRIC_NAMES:
        want, got = replayed[key], record[key]
        if key in LIST_METRICS:
            # an asymmetric actuator range is a pair [low, high] inside the list
            w_flat, g_flat = _flat(want), _flat(got) if isinstance(got, list) else None
            same = g_flat is not None and len(g_flat) == len(w_flat) and all(
                _is_number(g) and _close(float(w), float(g)) for w, g in zip(w_flat, g_flat))
            if not same:
                raise ParameterError(f"{run}: {key}: expected {json_ready(want)!r} (replayed in the accurate "
                                     f"simulator), got {_got(got)} in the record (tolerance {VERIFY_RTOL:g} relative)")
            continue
        if isinstance(want, (bool, np.bool_)):
            same = bool(want) == got
        elif not math.isfinite(want):
            same = got is None or (isinstance(got, float) and not math.isfinite(got))
        else:
            same = got is not None and math.isfinite(got) and _close(float(want), float(got))
        if not same:
            shown = want if isinstance(want, (bool, np.bool_)) else (float(want) if math.isfinite(want) else None)
            raise ParameterError(f"{run}: {key}: expected {json_ready(shown)!r} (replayed in the accurate "
                                 f"simulator), got {_got(got) if got is not None else 'null'} in the record "
                                 f"(tolerance {VERIFY_RTOL:g} relative)")


def _flat(values) -> list | None:
    """A list metric's numbers in order, a range ``[low, high]`` as its two bounds; None if it is not that."""
    out = []
    for v in values:
        if isinstance(v, (list, tuple)):
            if len(v) != 2:
                return None
            out.extend(v)
        else:
            out.append(v)
    return out


def _verify_monitored(want, got, run) -> None:
    """The replayed run's monitored limits against the record's: the same names, verdicts and (close) numbers."""
    if [m["name"] for m in want] != [m["name"] for m in got]:
        raise ParameterError(f"{run}: monitored_limits: expected {[m['name'] for m in want]!r} (the design's "
                             f"monitored limits), got {[m['name'] for m in got]!r} in the record")
    for w, g in zip(want, got):
        for key in ("respected", "min", "max", "first_violation_s"):
            a, b = w[key], g[key]
            if isinstance(a, bool):
                same = a == b
            elif a is None or not math.isfinite(a):
                same = b is None
            else:
                same = b is not None and _close(float(a), float(b))
            if not same:
                raise ParameterError(f"{run}: monitored_limits[{w['name']}].{key}: expected {json_ready(a)!r} "
                                     f"(replayed in the accurate simulator), got {_got(b)} in the record "
                                     f"(tolerance {VERIFY_RTOL:g} relative)")


def merge_chunks(chunks, names=None, verify: int = 0, design=None, progress=None) -> dict:
    """Merge chunk results (:class:`~flatdesign.simulation.sweeps.run.SweepResult` or their ``to_dict()``) into one summary.

    Chunks must share design fingerprint, seed and ``runs_total`` and cover
    every run index exactly once (a chunk may be empty); the statistics then
    equal those of the full sweep, and ``wall_time_s`` is the sum over chunks
    (compute time, not elapsed time). ``names`` (e.g. the file names) label
    the chunks in error messages; default ``chunk 1``, ``chunk 2``, ...

    Parameters
    ----------
    chunks : sequence of SweepResult or dict
        The parts, as results or as the JSON objects ``--chunk i/n --output`` writes.
    names : sequence of str, optional
        One label per part for the error messages.
    verify : int
        If > 0, replay this many runs (:func:`verify_indices`) of ``design``
        with the accurate simulator and refuse the merge, naming the part,
        the run and the key, if a record's draws differ from the seed's or a
        metric from the replay's (:data:`VERIFY_RTOL`).
    design : flatdesign.simulation.design.Design, optional
        Needed with ``verify``: its fingerprint (with the parts' spec) must
        be the parts'.
    progress : bool, optional
        tqdm bar over the replays; default only when stderr is a terminal.

    Returns
    -------
    dict
        The statistics of :func:`summarize` over the merged runs, plus
        ``wall_time_s`` (summed), ``seed``, ``design``, ``fingerprint``,
        ``spec``, ``runs_total``, ``chunk`` (None) and ``merged_chunks``; with
        ``verify``, also ``verified_runs`` and ``verify_rtol``.

    Raises
    ------
    flatdesign.errors.ParameterError
        Malformed parts, parts that disagree on fingerprint, seed or run
        count, a run missing or present twice, or a record the replay refutes.

    Notes
    -----
    Trust model: a part file is data from whoever wrote it. The checks here
    find parts that are malformed or inconsistent with each other; the
    fingerprint only says which design and spec a part *claims*, it is not a
    signature. ``verify`` detects records that the design does not
    reproduce (an edited metric, a relabelled seed or run index), for the
    runs it replays: an edit of ``m`` of ``N`` runs escapes ``K`` replays
    with probability about ``(1 - m/N)^K``.

    Examples
    --------
    >>> from flatdesign.simulation.design import load_design
    >>> from flatdesign.simulation.sweeps import sweep
    >>> d, spec = load_design("default"), SweepSpec(duration=5.0)
    >>> parts = [sweep(d, runs=3, seed=0, spec=spec, chunk=(i, 2), progress=False) for i in (1, 2)]
    >>> merge_chunks(parts)["runs"]
    3
    >>> merge_chunks(parts, verify=1, design=d)["verified_runs"]
    [1]
    """
    dicts = [c if isinstance(c, dict) or not hasattr(c, "to_dict") else c.to_dict() for c in chunks]
    if not dicts:
        raise ParameterError("chunks: expected at least one chunk result, got none")
    names = [f"chunk {i + 1}" for i in range(len(dicts))] if names is None else [str(n) for n in names]
    if len(names) != len(dicts):
        raise ParameterError(f"names: expected one name per chunk ({len(dicts)}), got {len(names)}")
    verify = check_int("verify", verify, minimum=0)
    per_chunk = [_check_chunk(d, n) for d, n in zip(dicts, names)]
    for key in ("fingerprint", "seed", "runs_total"):
        first = dicts[0][key]
        for d, n in zip(dicts[1:], names[1:]):
            if d[key] != first:
                raise ParameterError(f"merge: expected one {key} across chunks, got {first} in {names[0]} "
                                     f"and {d[key]} in {n}")
    total, seed = dicts[0]["runs_total"], dicts[0]["seed"]
    owner = {}
    records = []
    for recs, n in zip(per_chunk, names):
        for r in recs:
            if r["index"] in owner:
                raise ParameterError(f"merge: expected every run exactly once, got run {r['index']} in both "
                                     f"{owner[r['index']]} and {n}")
            owner[r["index"]] = n
            records.append(r)
    if len(owner) != total:
        missing = []
        for k in range(total):  # the first few only: never a set of runs_total elements
            if k not in owner:
                missing.append(k)
                if len(missing) > 10:
                    break
        shown = ", ".join(map(str, missing[:10])) + (", ..." if len(missing) > 10 else "")
        raise ParameterError(f"merge: expected runs 0..{total - 1} exactly once, got {len(owner)} runs "
                             f"(missing {total - len(owner)}: {shown}; is a chunk file missing?)")
    verified = []
    if verify:
        verified = _verify_merge(dicts, names, records, owner, verify, design, total, seed, progress)
    records = [{k: (float("nan") if v is None else v) for k, v in r.items()} for r in records]
    records.sort(key=lambda r: r["index"])
    wall = sum(float(d["wall_time_s"]) for d in dicts if _is_number(d.get("wall_time_s")))
    out = summarize(records)
    out.update({"wall_time_s": wall, "seed": seed,
                "design": dicts[0].get("design"), "fingerprint": dicts[0]["fingerprint"],
                "spec": dicts[0].get("spec"), "runs_total": total, "chunk": None, "merged_chunks": len(dicts)})
    if verify:
        out.update({"verified_runs": verified, "verify_rtol": VERIFY_RTOL})
    return out


def _verify_merge(dicts, names, records, owner, k, design, total, seed, progress) -> list:
    from flatdesign.simulation.design import Design  # SymPy and CasADi: only to rebuild a design
    if not isinstance(design, Design):
        raise ParameterTypeError(f"design: expected the Design the parts were made from (needed by verify), "
                                 f"got {describe(design)}")
    if k > total:
        raise ParameterError(f"verify: expected at most runs_total = {total} runs to replay, got {k}")
    spec = _spec_of(dicts[0], f"merge: {names[0]}")
    for d, n in zip(dicts[1:], names[1:]):
        if d.get("spec") != dicts[0].get("spec"):
            raise ParameterError(f"merge: expected one spec across chunks, got different ones in {names[0]} and {n}")
    expected = design_fingerprint(base_design(design, spec), spec)
    if expected != dicts[0]["fingerprint"]:
        raise ParameterError(f"merge: verify: the parts' fingerprint {dicts[0]['fingerprint']} is not that of "
                             f"design {design.name!r} with the parts' spec ({expected}): give the --design the "
                             "parts were made from")
    by_index = {r["index"]: r for r in records}
    indices = verify_indices(seed, total, k)
    if progress is None:
        progress = sys.stderr.isatty()
    from tqdm import tqdm  # optional: tqdm
    for index in tqdm(indices, disable=not progress, desc="verify", unit="run"):
        verify_record(design, spec, seed, by_index[index], f"merge: {owner[index]}")
    return indices

