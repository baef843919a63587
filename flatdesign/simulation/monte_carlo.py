"""Monte Carlo robustness sweeps of the closed loop, fast and replayable.

Each run ``k`` of a sweep with master ``seed`` draws, from its own generator
``numpy.random.default_rng(SeedSequence(seed, spawn_key=(k,)))`` (exactly
``SeedSequence(seed).spawn(N)[k]``, so it depends on neither ``N`` nor the
chunking):

* an initial position offset uniform in the disc of radius
  ``position_offset_m`` (0.3 m) on the first two flat-output components, and
  a heading offset uniform in ``+-heading_offset_rad`` (0.5 rad) on every
  angle of the plant state, from the design's initial state;
* each physical plant parameter (the DDWMR's ``r`` and ``d``) uniform within
  ``+-parameter_mismatch`` (10 %) of the controller's value;
* seeds for the measurement noise and the command disturbance (Fig. 12).
  Their models are the design's own when it has them (only the seed
  changes), else Gaussian with :class:`SweepSpec`'s standard deviations.

Run ``k`` is therefore a :class:`~flatdesign.simulation.design.Design` of its own
(:func:`run_design`), which the accurate simulator replays exactly
(:func:`replay`). The sweep itself runs the compiled kernel of
:mod:`flatdesign.simulation.fast_kernel` on a thread pool (ctypes releases the GIL) and
scores every run with :func:`flatdesign.simulation.metrics.tracking_metrics`, the one
definition of the metrics. Statistics are computed from the per-run records
only, so chunks run anywhere and merged (:func:`merge_chunks`) give the same
numbers as one full sweep.

Examples
--------
>>> from flatdesign.simulation.design import load_design
>>> res = sweep(load_design("default"), runs=4, seed=1, spec=SweepSpec(duration=20.0), progress=False)
>>> stats = res.summary()
>>> stats["runs"], sorted(stats["metrics"]["max_error_m"])
(4, ['median', 'p95'])
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import os
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from flatdesign.errors import ParameterError, ParameterTypeError, describe
from flatdesign.simulation.metrics import SCALAR_METRICS, tracking_metrics
from flatdesign.report.tables import json_ready
from flatdesign.validation import check_int

__all__ = ["SweepSpec", "RunSample", "SweepResult", "STAT_METRICS", "run_seed_sequence", "sample_run",
           "run_design", "replay", "sweep", "summarize", "merge_chunks", "parse_chunk", "chunk_indices",
           "design_fingerprint", "RECORD_KEYS"]

#: Metrics summarized by median and 95th percentile (the booleans are counted instead).
STAT_METRICS = SCALAR_METRICS
#: Keys every per-run record of a chunk file must have (what :func:`summarize` reads).
RECORD_KEYS = ("index",) + STAT_METRICS + ("settled", "actuator_limit_respected")
_SEED_MAX = 2**63 - 1
#: Default measurement noise of a sweep when the design has none: on the flat-output
#: components (m) and on the angles (rad); other states are measured exactly.
DEFAULT_POSITION_NOISE_M = 0.002
DEFAULT_ANGLE_NOISE_RAD = 0.005


def _real(name, value, unit, nonnegative=True):
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ParameterTypeError(f"{name}: expected a number in {unit}, got {describe(value)}")
    if not math.isfinite(value) or (nonnegative and value < 0):
        kind = "finite non-negative" if nonnegative else "finite"
        raise ParameterError(f"{name}: expected a {kind} number in {unit}, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class SweepSpec:
    """What a sweep randomizes, and how much.

    Parameters
    ----------
    position_offset_m : float
        Radius of the disc of initial position offsets (m).
    heading_offset_rad : float
        Half-width of the uniform initial heading offset (rad).
    parameter_mismatch : float
        Relative half-width of the plant's ``r`` and ``d`` around the
        controller's (0.1 = +-10 %); must be < 1.
    noise_std : tuple or None
        Measurement noise per plant state used when the design has none
        (default ``None``: :data:`DEFAULT_POSITION_NOISE_M` on the flat-output
        components, :data:`DEFAULT_ANGLE_NOISE_RAD` on the angles).
    disturbance_std : float or tuple
        Command disturbance per channel used when the design has none.
    duration : float or None
        Simulated time per run (s); ``None`` keeps the design's.
    """

    position_offset_m: float = 0.3
    heading_offset_rad: float = 0.5
    parameter_mismatch: float = 0.1
    noise_std: tuple | None = None
    disturbance_std: float | tuple = 0.02
    duration: float | None = None

    def __post_init__(self):
        for key, unit in (("position_offset_m", "m"), ("heading_offset_rad", "rad"), ("parameter_mismatch", "1")):
            object.__setattr__(self, key, _real(f"spec.{key}", getattr(self, key), unit))
        if self.parameter_mismatch >= 1:
            raise ParameterError(f"spec.parameter_mismatch: expected a fraction < 1, got {self.parameter_mismatch!r}")
        for key in ("noise_std", "disturbance_std"):
            vals = getattr(self, key)
            if vals is None:
                continue
            if isinstance(vals, (int, float)) and not isinstance(vals, bool):
                object.__setattr__(self, key, _real(f"spec.{key}", vals, "SI"))
                continue
            if isinstance(vals, (str, bytes)) or not hasattr(vals, "__len__"):
                raise ParameterTypeError(f"spec.{key}: expected numbers, got {describe(vals)}")
            object.__setattr__(self, key, tuple(_real(f"spec.{key}[{i}]", v, "SI") for i, v in enumerate(vals)))
        if self.duration is not None:
            d = _real("spec.duration", self.duration, "s")
            if d <= 0:
                raise ParameterError(f"spec.duration: expected a positive time in s, got {self.duration!r}")
            object.__setattr__(self, "duration", d)


@dataclass(frozen=True)
class RunSample:
    """The random draws of one run (everything needed to rebuild it).

    ``index`` >= 0; ``initial_state`` the plant's initial state (finite
    numbers); ``plant`` the plant's physical parameters (TOML key -> positive
    value); seeds integers in ``[0, 2**63 - 1]``.
    """

    index: int
    initial_state: tuple
    plant: dict
    noise_seed: int
    disturbance_seed: int

    def __post_init__(self):
        object.__setattr__(self, "index", check_int("sample.index", self.index, 0))
        vals = self.initial_state
        if isinstance(vals, (str, bytes)) or not hasattr(vals, "__len__"):
            raise ParameterTypeError(f"sample.initial_state: expected numbers, got {describe(vals)}")
        object.__setattr__(self, "initial_state", tuple(_real(f"sample.initial_state[{i}]", v, "SI", nonnegative=False)
                                                        for i, v in enumerate(vals)))
        if not isinstance(self.plant, dict):
            raise ParameterTypeError(f"sample.plant: expected a table of parameters, got {describe(self.plant)}")
        plant = {k: _real(f"sample.plant.{k}", v, "SI") for k, v in self.plant.items()}
        if any(v <= 0 for v in plant.values()):
            raise ParameterError(f"sample.plant: expected positive parameters, got {plant}")
        object.__setattr__(self, "plant", plant)
        for key in ("noise_seed", "disturbance_seed"):
            object.__setattr__(self, key, check_int(f"sample.{key}", getattr(self, key), 0, _SEED_MAX))

    @property
    def pose0(self) -> tuple:
        """The DDWMR's name for :attr:`initial_state`."""
        return self.initial_state

    def __hash__(self):
        return hash((self.index, self.initial_state, tuple(sorted(self.plant.items())), self.noise_seed,
                     self.disturbance_seed))


def run_seed_sequence(seed: int, index: int) -> np.random.SeedSequence:
    """Seed sequence of run ``index``: equal to ``SeedSequence(seed).spawn(N)[index]`` for any ``N > index``.

    Examples
    --------
    >>> import numpy as np
    >>> a = run_seed_sequence(7, 3).generate_state(2)
    >>> b = np.random.SeedSequence(7).spawn(10)[3].generate_state(2)
    >>> bool((a == b).all())
    True
    """
    seed = check_int("seed", seed, 0)
    index = check_int("index", index, 0)
    return np.random.SeedSequence(seed, spawn_key=(index,))


def sample_run(design, seed: int, index: int, spec: SweepSpec | None = None) -> RunSample:
    """Draw run ``index`` of the sweep with master ``seed``.

    Examples
    --------
    >>> from flatdesign.simulation.design import load_design
    >>> s = sample_run(load_design("default"), 0, 5)
    >>> s == sample_run(load_design("default"), 0, 5)
    True
    """
    spec = spec or SweepSpec()
    plant = design.model.plant
    rng = np.random.default_rng(run_seed_sequence(seed, index))
    angles = [i for i, s in enumerate(plant.state) if s in set(plant.angles)]
    physical = design.plant.physical_keys
    u = rng.random(2 + len(angles) + len(physical))
    x = np.array(design.initial.plant_state(), dtype=float)
    flat = [plant.state.index(c) for c in plant.flat_output]
    rho = spec.position_offset_m * math.sqrt(u[0])  # sqrt: uniform over the disc's area
    phi = 2.0 * math.pi * u[1]
    x[flat[0]] += rho * math.cos(phi)
    if len(flat) > 1:
        x[flat[1]] += rho * math.sin(phi)
    for j, i in enumerate(angles):
        x[i] += spec.heading_offset_rad * (2 * u[2 + j] - 1)
    m = spec.parameter_mismatch
    values = {k: design.plant.values[k] * (1 + m * (2 * u[2 + len(angles) + j] - 1)) for j, k in enumerate(physical)}
    noise_seed, dist_seed = (int(v) for v in rng.integers(0, _SEED_MAX, size=2))
    return RunSample(int(index), tuple(float(v) for v in x), values, noise_seed, dist_seed)


def _base_design(design, spec):
    if spec.duration is None:
        return design
    return dataclasses.replace(design, duration=spec.duration)


def _noise_std(design, spec):
    if spec.noise_std is not None:
        return spec.noise_std
    plant = design.model.plant
    angles, flat = set(plant.angles), set(plant.flat_output)
    return tuple(DEFAULT_POSITION_NOISE_M if s in flat else DEFAULT_ANGLE_NOISE_RAD if s in angles else 0.0
                 for s in plant.state)


def run_design(design, sample: RunSample, spec: SweepSpec | None = None):
    """The :class:`~flatdesign.simulation.design.Design` of one run (its plant is ``sample.plant``).

    Examples
    --------
    >>> from flatdesign.simulation.design import load_design
    >>> d = load_design("default")
    >>> run_design(d, sample_run(d, 0, 0)).noise.std
    (0.002, 0.002, 0.005)
    """
    from flatdesign.simulation.noise import Disturbance, MeasurementNoise
    spec = spec or SweepSpec()
    design = _base_design(design, spec)
    noise_std = design.noise.std if any(design.noise.std) else _noise_std(design, spec)
    noise = MeasurementNoise(std=noise_std, seed=sample.noise_seed, states=len(design.noise.std))
    dist = design.disturbance
    if dist.type == "none":
        dist = Disturbance(type="gaussian", std=spec.disturbance_std, seed=sample.disturbance_seed,
                           channels=dist.channels)
    elif dist.type == "gaussian":
        dist = dataclasses.replace(dist, seed=sample.disturbance_seed)
    # constant and step disturbances are deterministic: kept as designed
    initial = design.initial.with_plant_state(sample.initial_state)
    return dataclasses.replace(design, initial=initial, noise=noise, disturbance=dist)


def replay(design, seed: int, index: int, spec: SweepSpec | None = None):
    """Re-run run ``index`` with the accurate simulator: ``(sample, SimulationResult)``.

    Examples
    --------
    >>> import dataclasses
    >>> from flatdesign.simulation.design import load_design
    >>> sample, res = replay(load_design("default"), 0, 2, SweepSpec(duration=1.0))
    >>> res.state.shape
    (101, 3)
    """
    from flatdesign.simulation.simulator import simulate
    spec = spec or SweepSpec()
    sample = sample_run(design, seed, index, spec)
    return sample, simulate(run_design(design, sample, spec), plant_params=sample.plant)


def design_fingerprint(design, spec: SweepSpec) -> str:
    """Short hash of everything that determines a run (chunks must agree on it)."""
    return hashlib.sha256((repr(design) + repr(spec)).encode()).hexdigest()[:16]


def parse_chunk(text: str) -> tuple:
    """``"i/n"`` (1-based, ``1 <= i <= n``) -> ``(i, n)``.

    Examples
    --------
    >>> parse_chunk("2/8")
    (2, 8)
    """
    parts = str(text).split("/")
    try:
        i, n = int(parts[0]), int(parts[1])
        ok = len(parts) == 2 and 1 <= i <= n
    except (ValueError, IndexError):
        ok = False
    if not ok:
        raise ParameterError(f"chunk: expected i/n with 1 <= i <= n (e.g. 2/8), got {text!r}")
    return i, n


def chunk_indices(runs: int, chunk) -> range:
    """Run indices of chunk ``(i, n)``: contiguous slices as even as possible.

    Examples
    --------
    >>> list(chunk_indices(10, (2, 3)))
    [3, 4, 5]
    """
    runs = check_int("runs", runs, 1)
    if chunk is None:
        return range(runs)
    i, n = chunk
    return range((i - 1) * runs // n, i * runs // n)


class _Runner:
    """Kernel plus the shared per-design inputs (reference table, time grid)."""

    def __init__(self, design, spec, substeps):
        from flatdesign.simulation.fast_kernel import FastKernel
        self.design = _base_design(design, spec)
        self.spec = spec
        self.t = self.design.sample_times()
        self.ref = self.design.reference_vector(self.t)
        self.kernel = FastKernel(self.design.controller_config(), substeps)
        self.flat = [self.design.model.plant.state.index(c) for c in self.design.model.plant.flat_output]
        self.limits = self.design.inner.limits(self.design.plant.vector)

    def run(self, seed, index, keep_stride=None):
        sample = sample_run(self.design, seed, index, self.spec)
        d = run_design(self.design, sample, self.spec)
        n = self.t.size
        # The simulator's own noise generators, so a replay sees the same samples.
        noise = d.noise.samples(n)
        dist = d.disturbance.samples(self.t, d.controller.sample_time)
        plant = d.plant.replace(**sample.plant).vector
        out = self.kernel.run(self.ref, sample.initial_state, plant, d.initial.prolongation(), noise, dist)
        error = out.states[:n][:, self.flat] - self.ref[:, :len(self.flat)]
        metrics = tracking_metrics(self.t, error, out.actuators, out.flags[:, 0] > 0.5, self.limits)
        record = {"index": sample.index, "initial_state": list(sample.initial_state), "plant": dict(sample.plant),
                  "noise_seed": sample.noise_seed, "disturbance_seed": sample.disturbance_seed,
                  "diverged": out.failed_at is not None}
        record.update(metrics)
        trace = None
        if keep_stride:
            trace = (np.linalg.norm(error[::keep_stride], axis=1).astype(np.float32),
                     out.states[:n:keep_stride][:, self.flat[:2]].astype(np.float32))
        return record, trace


@dataclass(frozen=True, eq=False)
class SweepResult:
    """Per-run records of a sweep (or chunk) and how they were produced.

    ``traces`` (optional) holds, per run, ``|e|`` and ``(x, y)`` every
    ``keep_stride`` samples, on times ``trace_t``.
    """

    design_name: str
    fingerprint: str
    seed: int
    runs_total: int
    chunk: tuple | None
    records: list
    wall_time_s: float
    spec: SweepSpec
    trace_t: np.ndarray | None = None
    traces: list | None = None

    def summary(self) -> dict:
        """Statistics of these records (see :func:`summarize`) plus sweep identity.

        A chunk may hold no run (more chunks than runs): its statistics are then empty.
        """
        out = summarize(self.records, allow_empty=self.chunk is not None)
        out.update({"wall_time_s": self.wall_time_s, "seed": self.seed, "design": self.design_name,
                    "fingerprint": self.fingerprint, "runs_total": self.runs_total,
                    "chunk": list(self.chunk) if self.chunk else None})
        return out

    def to_dict(self, include_records: bool = True) -> dict:
        """JSON-ready dict (non-finite numbers -> ``None``); chunk files carry the records so they can be merged."""
        out = self.summary()
        out["spec"] = dataclasses.asdict(self.spec)
        if include_records:
            out["records"] = list(self.records)
        return json_ready(out)


def _stat(values, q):
    arr = np.array([np.nan if v is None else v for v in values], dtype=float)
    arr = arr[np.isfinite(arr)]
    return float(np.percentile(arr, q)) if arr.size else None


def summarize(records, allow_empty: bool = False) -> dict:
    """Median and 95th percentile of each metric in :data:`STAT_METRICS` over ``records``.

    Non-finite values (e.g. the steady-state error of a run that never
    settled) are left out of a metric's statistics; ``failed_to_settle``
    counts runs whose last sample is still outside the tolerance. No
    records is an error unless ``allow_empty`` (an empty chunk): then every
    statistic is ``None`` and every count 0.

    Examples
    --------
    >>> recs = [dict({m: float(i) for m in STAT_METRICS}, settled=i < 3, diverged=False,
    ...              actuator_limit_respected=True, index=i) for i in range(5)]
    >>> s = summarize(recs)
    >>> s["metrics"]["max_error_m"], s["failed_to_settle"]
    ({'median': 2.0, 'p95': 3.8}, 2)
    """
    records = list(records)
    if not records and not allow_empty:
        raise ParameterError("records: expected at least one run, got none")
    metrics = {m: {"median": _stat([r[m] for r in records], 50), "p95": _stat([r[m] for r in records], 95)}
               for m in STAT_METRICS}
    return {"runs": len(records), "metrics": metrics,
            "failed_to_settle": sum(1 for r in records if not r["settled"]),
            "diverged": sum(1 for r in records if r.get("diverged")),
            "actuator_limit_violations": sum(1 for r in records if not r["actuator_limit_respected"])}


def sweep(design, runs: int = 1000, seed: int = 0, spec: SweepSpec | None = None, chunk=None,
          workers: int | None = None, progress=None, substeps: int = 4, keep_stride: int | None = None,
          indices=None) -> SweepResult:
    """Run the Monte Carlo sweep (or chunk ``(i, n)`` of it) on all cores.

    Parameters
    ----------
    design : flatdesign.simulation.design.Design
    runs : int
        Runs in the full sweep (``N``).
    seed : int
        Master seed; run ``k`` is reproducible alone (:func:`replay`).
    spec : SweepSpec, optional
    chunk : tuple (i, n), optional
        Run only slice ``i`` of ``n`` (:func:`chunk_indices`), same seeds as the full sweep.
    workers : int, optional
        Threads (default: the number of CPUs).
    progress : bool, optional
        tqdm bar; default only when stderr is a terminal.
    substeps : int
        RK4 steps per sample (4 = the accurate simulator's default).
    keep_stride : int, optional
        Keep ``|e|`` and the path every ``keep_stride`` samples (for figures).
    indices : iterable of int, optional
        Explicit run indices (overrides ``chunk``).

    Returns
    -------
    SweepResult
    """
    spec = spec or SweepSpec()
    if not isinstance(spec, SweepSpec):
        raise ParameterTypeError(f"spec: expected a SweepSpec, got {describe(spec)}")
    seed = check_int("seed", seed, 0)
    runs = check_int("runs", runs, 1)
    if chunk is not None:
        chunk = parse_chunk(chunk) if isinstance(chunk, str) else tuple(chunk)
        if len(chunk) != 2:
            raise ParameterError(f"chunk: expected (i, n) with 1 <= i <= n, got {chunk!r}")
        parse_chunk(f"{chunk[0]}/{chunk[1]}")
    if indices is not None:
        todo = [check_int(f"indices[{i}]", k, 0, runs - 1) for i, k in enumerate(indices)]
    else:
        todo = list(chunk_indices(runs, chunk))  # may be empty: more chunks than runs
    if keep_stride is not None:
        keep_stride = check_int("keep_stride", keep_stride, 1)
    workers = check_int("workers", workers, 1) if workers is not None else (os.cpu_count() or 1)
    substeps = check_int("substeps", substeps)
    start = time.perf_counter()
    base = _base_design(design, spec)
    results = []
    if todo:  # an empty chunk compiles nothing
        runner = _Runner(design, spec, substeps)
        if progress is None:
            progress = sys.stderr.isatty()
        from tqdm import tqdm
        with ThreadPoolExecutor(max_workers=workers) as pool, \
                tqdm(total=len(todo), disable=not progress, desc="sweep", unit="run") as bar:
            for item in pool.map(lambda k: runner.run(seed, k, keep_stride), todo):
                results.append(item)
                bar.update(1)
    wall = time.perf_counter() - start
    records = [r for r, _ in results]
    traces = [tr for _, tr in results] if keep_stride else None
    trace_t = base.sample_times()[::keep_stride] if keep_stride else None
    return SweepResult(design.name, design_fingerprint(base, spec), seed, runs, chunk, records, wall,
                       spec, trace_t, traces)


def _json_kind(value) -> str:
    """How a JSON value reads in a message: 'a list', 'a string', ... (no quoting of the value)."""
    if value is None:
        return "null"
    for types, text in ((bool, "a boolean"), (dict, "an object"), (list, "a list"), (str, "a string"),
                        ((int, float), "a number")):
        if isinstance(value, types):
            return text
    return f"a {type(value).__name__}"


def _check_chunk(chunk, name) -> list:
    """Validate one chunk (a :meth:`SweepResult.to_dict`, e.g. read from a file) and return its records."""
    where = f"merge: {name}"
    if not isinstance(chunk, dict):
        raise ParameterError(f"{where}: expected a chunk file written by 'sweep --chunk' (a JSON object), "
                             f"got {_json_kind(chunk)}")
    for key, kind, ok in (("fingerprint", "a string", lambda v: isinstance(v, str)),
                          ("seed", "an integer >= 0", lambda v: _is_int(v) and v >= 0),
                          ("runs_total", "an integer >= 1", lambda v: _is_int(v) and v >= 1)):
        if key not in chunk:
            raise ParameterError(f"{where}: expected a {key} entry (a chunk file written by 'sweep --chunk'), "
                                 "got none")
        if not ok(chunk[key]):
            raise ParameterError(f"{where}: {key}: expected {kind}, got {_json_kind(chunk[key])}")
    records = chunk.get("records")
    if not isinstance(records, list):
        raise ParameterError(f"{where}: records: expected a list of per-run records (write chunks with --chunk), "
                             f"got {'none' if 'records' not in chunk else _json_kind(records)}")
    total = chunk["runs_total"]
    for pos, rec in enumerate(records):
        if not isinstance(rec, dict):
            raise ParameterError(f"{where}: records[{pos}]: expected a run record (an object), got {_json_kind(rec)}")
        index = rec.get("index")
        if not _is_int(index):
            raise ParameterError(f"{where}: records[{pos}].index: expected an integer run index, "
                                 f"got {'none' if 'index' not in rec else _json_kind(index)}")
        if not 0 <= index < total:
            raise ParameterError(f"{where}: records[{pos}].index: expected a run index in 0..{total - 1}, got {index}")
        missing = [k for k in RECORD_KEYS if k not in rec]
        if missing:
            raise ParameterError(f"{where}: record of run {index}: expected the metrics {', '.join(RECORD_KEYS[1:])}, "
                                 f"got none for {', '.join(missing)}")
        for k in STAT_METRICS:
            v = rec[k]
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float))):
                raise ParameterError(f"{where}: record of run {index}: {k}: expected a number or null, "
                                     f"got {_json_kind(v)}")
        for k in ("settled", "actuator_limit_respected"):
            if not isinstance(rec[k], bool):
                raise ParameterError(f"{where}: record of run {index}: {k}: expected a boolean, "
                                     f"got {_json_kind(rec[k])}")
    return records


def _is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def merge_chunks(chunks, names=None) -> dict:
    """Merge chunk results (``SweepResult`` or their :meth:`~SweepResult.to_dict`) into one summary.

    Chunks must share design fingerprint, seed and ``runs_total`` and cover
    every run index exactly once (a chunk may be empty); the statistics then
    equal those of the full sweep, and ``wall_time_s`` is the sum over chunks
    (compute time, not elapsed time). ``names`` (e.g. the file names) label
    the chunks in error messages; default ``chunk 1``, ``chunk 2``, ...

    Examples
    --------
    >>> from flatdesign.simulation.design import load_design
    >>> d, spec = load_design("default"), SweepSpec(duration=5.0)
    >>> parts = [sweep(d, runs=3, seed=0, spec=spec, chunk=(i, 2), progress=False) for i in (1, 2)]
    >>> merge_chunks(parts)["runs"]
    3
    """
    dicts = [c.to_dict() if isinstance(c, SweepResult) else c for c in chunks]
    if not dicts:
        raise ParameterError("chunks: expected at least one chunk result, got none")
    names = [f"chunk {i + 1}" for i in range(len(dicts))] if names is None else [str(n) for n in names]
    if len(names) != len(dicts):
        raise ParameterError(f"names: expected one name per chunk ({len(dicts)}), got {len(names)}")
    per_chunk = [_check_chunk(d, n) for d, n in zip(dicts, names)]
    for key in ("fingerprint", "seed", "runs_total"):
        first = dicts[0][key]
        for d, n in zip(dicts[1:], names[1:]):
            if d[key] != first:
                raise ParameterError(f"merge: expected one {key} across chunks, got {first} in {names[0]} "
                                     f"and {d[key]} in {n}")
    total = dicts[0]["runs_total"]
    owner = {}
    records = []
    for recs, n in zip(per_chunk, names):
        for r in recs:
            if r["index"] in owner:
                raise ParameterError(f"merge: expected every run exactly once, got run {r['index']} in both "
                                     f"{owner[r['index']]} and {n}")
            owner[r["index"]] = n
            records.append({k: (float("nan") if v is None else v) for k, v in r.items()})
    if len(owner) != total:
        missing = sorted(set(range(total)) - set(owner))
        shown = ", ".join(map(str, missing[:10])) + (", ..." if len(missing) > 10 else "")
        raise ParameterError(f"merge: expected runs 0..{total - 1} exactly once, got {len(owner)} runs "
                             f"(missing {len(missing)}: {shown}; is a chunk file missing?)")
    records.sort(key=lambda r: r["index"])
    wall = sum(float(d["wall_time_s"]) for d in dicts
               if isinstance(d.get("wall_time_s"), (int, float)) and not isinstance(d.get("wall_time_s"), bool))
    out = summarize(records)
    out.update({"wall_time_s": wall, "seed": dicts[0]["seed"],
                "design": dicts[0].get("design"), "fingerprint": dicts[0]["fingerprint"], "runs_total": total,
                "chunk": None, "merged_chunks": len(dicts)})
    return out
