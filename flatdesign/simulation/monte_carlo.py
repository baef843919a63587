"""Monte Carlo robustness sweeps of the closed loop, fast and replayable.

Each run ``k`` of a sweep with master ``seed`` draws, from its own generator
``numpy.random.default_rng(SeedSequence(seed, spawn_key=(k,)))`` (exactly
``SeedSequence(seed).spawn(N)[k]``, so it depends on neither ``N`` nor the
chunking):

* an initial position offset uniform in the disc of radius
  ``position_offset_m`` (0.3 m) on the first two flat-output components, and
  a heading offset uniform in ``+-heading_offset_rad`` (0.5 rad) on every
  angle of the plant state, from the design's initial state;
* each physical plant parameter (e.g. a radius and a length) uniform within
  ``+-parameter_mismatch`` (10 %) of the controller's value;
* seeds for the measurement noise and the command disturbance (Fig. 12).
  Their models are the design's own when it has them (only the seed
  changes), else Gaussian with :class:`SweepSpec`'s standard deviations.

The spreads are a :class:`SweepSpec`: the defaults above, overridden by the
design's ``[sweep]`` table (:class:`~flatdesign.simulation.design.SweepSpreads`)
and by the caller (``flatdesign sweep``'s flags).

Run ``k`` is therefore a :class:`~flatdesign.simulation.design.Design` of its own
(:func:`run_design`), which the accurate simulator replays exactly
(:func:`replay`). The sweep itself runs batches of runs in the compiled
kernel (:func:`batch_job`, :class:`~flatdesign.simulation.fast_kernel.BatchJob`):
the draws above, the noise and disturbance samples and the metrics of
:func:`flatdesign.simulation.metrics.tracking_metrics` (the one definition;
the kernel agrees with it to 1e-12) are computed in C, bit-identical to
:func:`sample_run`, ``MeasurementNoise.samples`` and ``Disturbance.samples``.
Batches run on a thread pool or a Dask cluster
(:mod:`flatdesign.simulation.sweep_engine`); their records go column by column
to memory or to a records file (:mod:`flatdesign.simulation.sweep_records`),
which an interrupted sweep keeps and ``resume`` continues. Statistics are
computed from the records only, so chunks run anywhere and merged
(:func:`merge_chunks`) give the same numbers as one full sweep.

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
import re
import sys
import time
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from flatdesign.errors import OutputPathError, ParameterError, ParameterTypeError, SweepInterrupted, describe
from flatdesign.jsonio import json_ready
from flatdesign.limits import (
    DEFAULT_ANGLE_NOISE_RAD,
    DEFAULT_POSITION_NOISE_M,
    MAX_RUNS,
    SEED_MAX,
    SWEEP_DEFAULT_RUNS,
    SWEEP_DEFAULT_SEED,
    SWEEP_DEFAULTS,
)
from flatdesign.simulation.metrics import METRIC_NAMES, SCALAR_METRICS, tracking_metrics
from flatdesign.simulation.sweep_records import FRACTION_METRICS, NULLABLE_METRICS, percentiles
from flatdesign.validation import check_int, check_real, check_substeps

__all__ = ["SweepSpec", "RunSample", "SweepResult", "STAT_METRICS", "run_seed_sequence", "sample_run",
           "run_design", "replay", "sweep", "summarize", "merge_chunks", "parse_chunk", "chunk_indices",
           "design_fingerprint", "RECORD_KEYS", "MAX_RUNS", "SEED_MAX", "RECORD_DRAWS", "CHUNK_RECORD_KEYS",
           "NULLABLE_METRICS", "FRACTION_METRICS", "VERIFY_RTOL", "VERIFY_ATOL", "verify_indices"]

#: Metrics summarized by median and 95th percentile (the booleans are counted instead).
STAT_METRICS = SCALAR_METRICS
#: Keys every per-run record of a chunk file must have (what :func:`summarize` reads).
RECORD_KEYS = ("index",) + STAT_METRICS + ("settled", "actuator_limit_respected")
_SEED_MAX = SEED_MAX


@dataclass(frozen=True)
class SweepSpec:
    """What a sweep randomizes, and how much.

    Every value is checked by :func:`flatdesign.simulation.design.check_spread`
    (plausibility ranges :data:`~flatdesign.limits.SWEEP_RANGES`; defaults :data:`~flatdesign.limits.SWEEP_DEFAULTS`).

    Parameters
    ----------
    position_offset_m : float
        Radius of the disc of initial position offsets (m).
    heading_offset_rad : float
        Half-width of the uniform initial heading offset (rad).
    parameter_mismatch : float
        Relative half-width of the plant's physical parameters around the
        controller's (0.1 = +-10 %), at most 0.9.
    noise_std : tuple or None
        Measurement noise per plant state used when the design has none
        (default ``None``: :data:`DEFAULT_POSITION_NOISE_M` on the flat-output
        components, :data:`DEFAULT_ANGLE_NOISE_RAD` on the angles).
    disturbance_std : float or tuple
        Command disturbance per channel used when the design has none.
    duration : float or None
        Simulated time per run (s); ``None`` keeps the design's.

    Raises
    ------
    flatdesign.errors.ParameterError
        A spread outside its plausible range, named ``spec.<field>``.

    Examples
    --------
    >>> SweepSpec(heading_offset_rad=0.2).parameter_mismatch
    0.1
    """

    position_offset_m: float = SWEEP_DEFAULTS["position_offset_m"]
    heading_offset_rad: float = SWEEP_DEFAULTS["heading_offset_rad"]
    parameter_mismatch: float = SWEEP_DEFAULTS["parameter_mismatch"]
    noise_std: tuple | None = SWEEP_DEFAULTS["noise_std"]
    disturbance_std: float | tuple = SWEEP_DEFAULTS["disturbance_std"]
    duration: float | None = SWEEP_DEFAULTS["duration"]

    def __post_init__(self):
        from flatdesign.simulation.design import check_spread
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if value is not None:
                object.__setattr__(self, f.name, check_spread(f.name, value, f"spec.{f.name}"))

    @classmethod
    def from_design(cls, design, **overrides) -> SweepSpec:
        """The spreads of ``design``'s ``[sweep]`` table over the defaults, and ``overrides`` (not ``None``) over those.

        Examples
        --------
        >>> from flatdesign.simulation.design import load_design
        >>> SweepSpec.from_design(load_design("default"), heading_offset_rad=0.1).heading_offset_rad
        0.1
        """
        values = dict(design.sweep.given()) if getattr(design, "sweep", None) is not None else {}
        values.update({k: v for k, v in overrides.items() if v is not None})
        return cls(**values)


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
        object.__setattr__(self, "initial_state", tuple(check_real(f"sample.initial_state[{i}]", v, "SI")
                                                        for i, v in enumerate(vals)))
        if not isinstance(self.plant, dict):
            raise ParameterTypeError(f"sample.plant: expected a table of parameters, got {describe(self.plant)}")
        object.__setattr__(self, "plant", {k: check_real(f"sample.plant.{k}", v, "SI", positive=True)
                                           for k, v in self.plant.items()})
        for key in ("noise_seed", "disturbance_seed"):
            object.__setattr__(self, key, check_int(f"sample.{key}", getattr(self, key), 0, _SEED_MAX))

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
    spec = SweepSpec.from_design(design) if spec is None else spec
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


def _check_spread_sizes(design, spec):
    """The spec's standard deviations fit the plant: one noise value per state, one or m disturbance values."""
    states = design.model.plant.state
    m = len(design.model.plant.flat_output)
    if spec.noise_std is not None and (not isinstance(spec.noise_std, tuple) or len(spec.noise_std) != len(states)):
        got = len(spec.noise_std) if isinstance(spec.noise_std, tuple) else 1
        raise ParameterError(f"noise_std: expected {len(states)} values, one per plant state "
                             f"({', '.join(s.name for s in states)}), got {got} (--noise-std or [sweep] noise_std)")
    if isinstance(spec.disturbance_std, tuple) and len(spec.disturbance_std) not in (1, m):
        raise ParameterError(f"disturbance_std: expected 1 or {m} values (one per flat-output channel), got "
                             f"{len(spec.disturbance_std)} (--disturbance-std or [sweep] disturbance_std)")


def _disturbance_std(spec):
    std = spec.disturbance_std
    return std[0] if isinstance(std, tuple) and len(std) == 1 else std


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
    spec = SweepSpec.from_design(design) if spec is None else spec
    design = _base_design(design, spec)
    _check_spread_sizes(design, spec)
    noise_std = design.noise.std if any(design.noise.std) else _noise_std(design, spec)
    noise = MeasurementNoise(std=noise_std, seed=sample.noise_seed, states=len(design.noise.std))
    dist = design.disturbance
    if dist.type == "none":
        dist = Disturbance(type="gaussian", std=_disturbance_std(spec), seed=sample.disturbance_seed,
                           channels=dist.channels)
    elif dist.type == "gaussian":
        dist = dataclasses.replace(dist, seed=sample.disturbance_seed)
    # constant and step disturbances are deterministic: kept as designed
    initial = design.initial.with_plant_state(sample.initial_state)
    return dataclasses.replace(design, initial=initial, noise=noise, disturbance=dist)


def batch_job(design, seed: int, spec: SweepSpec | None = None, substeps: int | None = None):
    """The :class:`~flatdesign.simulation.fast_kernel.BatchJob` of a sweep: what a worker needs to run its runs.

    The same models as :func:`run_design` (the design's noise and
    disturbance when it has them, else the spec's), as arrays for the C
    kernel; compiled on first use.

    Examples
    --------
    >>> from flatdesign.simulation.design import load_design
    >>> job = batch_job(load_design("default"), 0, SweepSpec(duration=2.0))
    >>> job.samples, job.dist_mode == 1
    (201, True)
    """
    from flatdesign.simulation.fast_kernel import (
        DIST_FILTERED,
        DIST_TABLE,
        DIST_WHITE,
        BatchJob,
        _structure,
        batch_fields,
        kernel_source,
    )
    from flatdesign.simulation.metrics import SETTLING_TOLERANCE_M
    from flatdesign.simulation.noise import Disturbance, butterworth_stationary
    spec = SweepSpec.from_design(design) if spec is None else spec
    if not isinstance(spec, SweepSpec):
        raise ParameterTypeError(f"spec: expected a SweepSpec, got {describe(spec)}")
    seed = check_int("seed", seed, 0, _SEED_MAX)
    substeps = check_substeps(substeps)
    base = _base_design(design, spec)
    _check_spread_sizes(base, spec)
    _check_mismatch(base, spec)
    config = base.controller_config()
    t = base.sample_times()
    Ts = base.controller.sample_time
    noise_std = base.noise.std if any(base.noise.std) else _noise_std(base, spec)
    noise_std = noise_std if any(noise_std) else None  # MeasurementNoise.samples draws nothing then
    dist = base.disturbance
    m = dist.channels
    table = filt = None
    if dist.type == "none":
        dist = Disturbance(type="gaussian", std=_disturbance_std(spec), channels=m)
    if dist.type == "gaussian":
        mode = DIST_WHITE
        if dist.bandwidth_hz is not None and dist.bandwidth_hz < 0.5 / Ts:
            b, a, P, variance = butterworth_stationary(dist.bandwidth_hz, Ts)
            L = np.linalg.cholesky(P + 1e-300 * np.eye(len(P)))  # as Disturbance.samples
            mode, filt = DIST_FILTERED, (b, a, L, math.sqrt(variance))
        std = dist.std
    else:  # constant and step disturbances are deterministic: one table for every run
        mode, std, table = DIST_TABLE, (0.0,) * m, dist.samples(t, Ts)
    return BatchJob(kernel_source(config, substeps), batch_fields(config), seed, base.reference_vector(t), Ts,
                    SETTLING_TOLERANCE_M, (spec.position_offset_m, spec.heading_offset_rad, spec.parameter_mismatch),
                    base.initial.plant_state(), config.initial_state(base.initial.prolongation()),
                    base.plant.vector, base.inner.limits(base.plant.vector), _structure(config), noise_std, mode,
                    std, table, filt)


def _check_mismatch(design, spec):
    """Every plant a run may draw must be a valid plant: the spread's extremes within the parameters' ranges."""
    m = spec.parameter_mismatch
    for key in design.plant.physical_keys:
        for factor in (1 - m, 1 + m):
            try:
                design.plant.replace(**{key: design.plant.values[key] * factor})
            except (ParameterError, ParameterTypeError) as exc:
                raise ParameterError(f"sweep.parameter_mismatch: {m:g} draws plants outside the plausible range "
                                     f"of {key} ({exc})") from None


def replay(design, seed: int, index: int, spec: SweepSpec | None = None):
    """Re-run run ``index`` with the accurate simulator: ``(sample, SimulationResult)``.

    The run's random draws come from ``seed`` and ``index`` alone
    (:func:`sample_run`), so this is the run :func:`sweep` computed, with the
    same trajectory.

    Parameters
    ----------
    design : flatdesign.simulation.design.Design
        The design the sweep ran.
    seed : int
        The sweep's master seed.
    index : int
        The run, ``0 <= index``.
    spec : SweepSpec, optional
        The sweep's spreads (default :meth:`SweepSpec.from_design`).

    Returns
    -------
    sample : RunSample
        The run's draws: initial state, plant parameters, noise and disturbance seeds.
    result : flatdesign.simulation.simulator.SimulationResult
        The run in :func:`flatdesign.simulation.simulator.simulate`.

    Examples
    --------
    >>> import dataclasses
    >>> from flatdesign.simulation.design import load_design
    >>> sample, res = replay(load_design("default"), 0, 2, SweepSpec(duration=1.0))
    >>> res.state.shape
    (101, 3)
    """
    from flatdesign.simulation.simulator import simulate
    spec = SweepSpec.from_design(design) if spec is None else spec
    sample = sample_run(design, seed, index, spec)
    return sample, simulate(run_design(design, sample, spec), plant_params=sample.plant)


def design_fingerprint(design, spec: SweepSpec, substeps: int | None = None) -> str:
    """Short hash of everything that determines a run (chunks must agree on it); the same in every process.

    It covers the plant (by name), every value of the design and the spec,
    how the plant is stepped (:func:`~flatdesign.simulation.simulator.plant_integrator`:
    records made with RK4 substeps are not resumed or merged with exact-flow
    ones) and the batch kernel's own C (:func:`~flatdesign.simulation.fast_kernel.kernel_revision`:
    records of another kernel may differ in the last bits of a sum), not the
    plant model's Python objects (whose ``repr`` holds memory addresses,
    different in each process).

    Examples
    --------
    >>> from flatdesign.simulation.design import load_design
    >>> design_fingerprint(load_design("default"), SweepSpec()) == design_fingerprint(load_design("default"), SweepSpec())
    True
    """
    from flatdesign.simulation.fast_kernel import kernel_revision
    from flatdesign.simulation.simulator import plant_integrator
    parts = [design.model.name, repr(design.plant.values), repr(design.reference), repr(design.controller),
             repr(design.initial.values), repr(design.duration), repr(design.disturbance), repr(design.noise),
             design.name, design.description, repr(design.sweep), repr(spec), plant_integrator(design.model, substeps),
             kernel_revision()]
    return hashlib.sha256("\0".join(parts).encode()).hexdigest()[:16]


_CHUNK = re.compile(r"([0-9]{1,8})/([0-9]{1,8})")


def parse_chunk(text: str) -> tuple:
    """``"i/n"`` (1-based, ``1 <= i <= n <= MAX_RUNS``, ASCII digits) -> ``(i, n)``.

    Examples
    --------
    >>> parse_chunk("2/8")
    (2, 8)
    """
    match = _CHUNK.fullmatch(text) if isinstance(text, str) else None
    ok = match is not None and 1 <= int(match[1]) <= int(match[2]) <= MAX_RUNS
    if not ok:
        shown = repr(text) if not isinstance(text, str) or len(text) <= 40 else repr(text[:40] + "...")
        raise ParameterError(f"chunk: expected i/n with 1 <= i <= n <= {MAX_RUNS} (e.g. 2/8), got {shown}")
    return int(match[1]), int(match[2])


def chunk_indices(runs: int, chunk) -> range:
    """Run indices of chunk ``(i, n)``: contiguous slices as even as possible (``runs <= MAX_RUNS``).

    Examples
    --------
    >>> list(chunk_indices(10, (2, 3)))
    [3, 4, 5]
    """
    runs = check_int("runs", runs, 1, MAX_RUNS)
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


#: Runs' worth of samples one batch aims at (about half a second of kernel time): short enough for a
#: smooth progress bar and for losing little to an interrupt, long enough that a task's overhead is noise.
BATCH_SAMPLES = 2_000_000
#: Most runs in one batch.
MAX_BATCH = 4096


def record_layout(job) -> dict:
    """Columns of a sweep's records (name -> (dtype, width)): identity, seeds, outcome bits, the kernel's numbers."""
    layout = {"index": ("<i8", 1), "noise_seed": ("<i8", 1), "disturbance_seed": ("<i8", 1), "bits": ("u1", 1)}
    layout.update({name: ("<f8", width) for name, width in job.fields})
    return layout


def _columns(job, out) -> dict:
    """A :class:`~flatdesign.simulation.fast_kernel.BatchOutput` as record columns."""
    cols = {"index": out.ints[:, 0], "noise_seed": out.ints[:, 1], "disturbance_seed": out.ints[:, 2],
            "bits": out.ints[:, 3].astype(np.uint8)}
    pos = 0
    for name, width in job.fields:
        cols[name] = out.values[:, pos:pos + width] if width > 1 else out.values[:, pos]
        pos += width
    return cols


_BITS = {"diverged": 1, "settled": 2, "actuator_limit_respected": 4}
_LISTS = ("initial_state", "max_error_per_channel_m", "peak_actuators")


def _dicts(store, physical_keys, limits, rows=None) -> list:
    """The store's finished records (or those at positions ``rows`` among them) as chunk-file dicts."""
    cols = {k: store.column(k) if rows is None else store.column(k)[rows] for k in store.layout}
    n = len(cols["index"])
    as_rows = {k: (v.reshape(n, -1) if k in _LISTS or k == "plant" else v).tolist() for k, v in cols.items()}
    limits = [float(v) for v in limits]
    out = []
    for i in range(n):
        bits = as_rows["bits"][i]
        rec = {"index": as_rows["index"][i], "initial_state": as_rows["initial_state"][i],
               "plant": dict(zip(physical_keys, as_rows["plant"][i])), "noise_seed": as_rows["noise_seed"][i],
               "disturbance_seed": as_rows["disturbance_seed"][i], "diverged": bool(bits & 1)}
        for key in METRIC_NAMES:
            if key in _BITS:
                rec[key] = bool(bits & _BITS[key])
            elif key == "actuator_limits":
                rec[key] = list(limits)
            else:
                rec[key] = as_rows[key][i]
        out.append(rec)
    return out


def _summary_of_columns(n, metric_column, bits) -> dict:
    """The statistics of :func:`summarize`, from columns (``metric_column(name)`` -> values, ``bits``)."""
    bits = np.asarray(bits, dtype=np.uint8)
    metrics = {}
    for m in STAT_METRICS:
        median, p95 = percentiles(metric_column(m))
        metrics[m] = {"median": median, "p95": p95}
    return {"runs": int(n), "metrics": metrics,
            "failed_to_settle": int(np.count_nonzero((bits & 2) == 0)),
            "diverged": int(np.count_nonzero(bits & 1)),
            "actuator_limit_violations": int(np.count_nonzero((bits & 4) == 0))}


@dataclass(frozen=True, eq=False)
class SweepResult:
    """Per-run records of a sweep (or chunk) and how they were produced.

    ``store`` holds the records column by column
    (:class:`~flatdesign.simulation.sweep_records.RecordStore`, in memory or
    a records file); :attr:`records` gives them as dicts. ``traces``
    (optional) holds, per run, ``|e|`` and the first two flat outputs every
    ``keep_stride`` samples, on times ``trace_t``.
    """

    design_name: str
    fingerprint: str
    seed: int
    runs_total: int
    chunk: tuple | None
    store: object
    wall_time_s: float
    spec: SweepSpec
    physical_keys: tuple = ()
    actuator_limits: tuple = ()
    trace_t: np.ndarray | None = None
    traces: list | None = None

    @cached_property
    def records(self) -> list:
        """The per-run records as dicts, in run order (a chunk file's ``records``)."""
        return _dicts(self.store, self.physical_keys, self.actuator_limits)

    def summary(self) -> dict:
        """Statistics of these records (see :func:`summarize`) plus sweep identity and spreads.

        A chunk may hold no run (more chunks than runs): its statistics are then empty.

        Returns
        -------
        dict
            :func:`summarize`'s ``runs``, ``metrics`` (``{metric: {"median", "p95"}}``
            over :data:`STAT_METRICS`), ``failed_to_settle``, ``diverged`` and
            ``actuator_limit_violations``, plus ``wall_time_s``, ``seed``,
            ``design``, ``fingerprint``, ``spec`` (the spreads), ``runs_total``
            and ``chunk``.

        Raises
        ------
        flatdesign.errors.ParameterError
            A whole sweep (not a chunk) without any finished run.

        Examples
        --------
        >>> from flatdesign.simulation.design import load_design
        >>> result = sweep(load_design("default"), runs=2, seed=1, spec=SweepSpec(duration=2.0), progress=False)
        >>> summary = result.summary()
        >>> summary["runs"], summary["seed"], sorted(summary["metrics"]["max_error_m"])
        (2, 1, ['median', 'p95'])
        """
        n = self.store.done_count()
        if not n and self.chunk is None:
            raise ParameterError("records: expected at least one run, got none")
        out = _summary_of_columns(n, self.store.column, self.store.column("bits"))
        out.update({"wall_time_s": self.wall_time_s, "seed": self.seed, "design": self.design_name,
                    "fingerprint": self.fingerprint, "spec": dataclasses.asdict(self.spec),
                    "runs_total": self.runs_total, "chunk": list(self.chunk) if self.chunk else None})
        return out

    def verify(self, design, k: int, progress=None) -> list:
        """Replay ``k`` of the finished runs in the accurate simulator, as ``sweep --verify K`` does; their indices.

        The runs are drawn from the seed (:func:`verify_indices` over the
        finished runs), so a check is reproducible; a record whose draws or
        metrics differ from the replay's (:data:`VERIFY_RTOL`) is refused.
        It detects false records among the runs it replays, e.g. from a
        cluster's worker, it does not authenticate the others.

        Raises
        ------
        flatdesign.errors.ParameterError
            ``design`` is not the one swept, or a record that does not match,
            naming its run and the first key that differs.

        Examples
        --------
        >>> from flatdesign.simulation.design import load_design
        >>> d = load_design("default")
        >>> sweep(d, runs=4, seed=1, spec=SweepSpec(duration=2.0), progress=False).verify(d, 1)
        [3]
        """
        n = self.store.done_count()
        k = check_int("verify", k, 1, max(1, n))
        expected = design_fingerprint(_base_design(design, self.spec), self.spec)
        if expected != self.fingerprint:
            raise ParameterError(f"verify: expected the design the sweep ran (fingerprint {self.fingerprint}), got "
                                 f"one of fingerprint {expected}")
        rows = verify_indices(self.seed, n, k)
        if progress is None:
            progress = sys.stderr.isatty()
        from tqdm import tqdm
        records = _dicts(self.store, self.physical_keys, self.actuator_limits, rows)
        for record in tqdm(records, disable=not progress, desc="verify", unit="run"):
            _verify_run(design, self.spec, self.seed, json_ready(record), "verify")
        return sorted(r["index"] for r in records)

    def to_dict(self, include_records: bool = True) -> dict:
        """JSON-ready dict (non-finite numbers -> ``None``); chunk files carry the records so they can be merged."""
        out = self.summary()
        if include_records:
            out["records"] = list(self.records)
        return json_ready(out)


def summarize(records, allow_empty: bool = False) -> dict:
    """Median and 95th percentile of each metric in :data:`STAT_METRICS` over ``records``.

    Non-finite values (e.g. the steady-state error of a run that never
    settled) are left out of a metric's statistics; ``failed_to_settle``
    counts runs whose last sample is still outside the tolerance. No
    records is an error unless ``allow_empty`` (an empty chunk): then every
    statistic is ``None`` and every count 0. The numbers are those of
    :meth:`SweepResult.summary` for the same runs (one definition, on columns).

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
    bits = np.array([(1 if r.get("diverged") else 0) | (2 if r["settled"] else 0)
                     | (4 if r["actuator_limit_respected"] else 0) for r in records], dtype=np.uint8)
    column = (lambda m: np.array([np.nan if r[m] is None else r[m] for r in records], dtype=float))
    return _summary_of_columns(len(records), column, bits)


def _batches(indices, slots, batch) -> list:
    """Batches of at most ``batch`` consecutive run indices (``indices[p]`` stored in slot ``slots[p]``)."""
    from flatdesign.simulation.sweep_engine import Batch
    out = []
    p, n = 0, len(indices)
    while p < n:
        q = p + 1
        while q < n and q - p < batch and indices[q] == indices[q - 1] + 1 and slots[q] == slots[q - 1] + 1:
            q += 1
        out.append(Batch(int(slots[p]), int(indices[p]), q - p))
        p = q
    return out


def _batch_size(samples, todo, workers, batch):
    if batch is not None:
        return check_int("batch", batch, 1, MAX_BATCH)
    size = max(1, min(MAX_BATCH, BATCH_SAMPLES // max(1, samples)))
    return max(1, min(size, -(-todo // (4 * workers))))  # at least 4 batches per thread when there are few runs


def _header(design, fingerprint, seed, runs, chunk, spec) -> dict:
    return {"design": design.name, "fingerprint": fingerprint, "seed": seed, "runs_total": runs,
            "chunk": list(chunk) if chunk else None, "spec": json_ready(dataclasses.asdict(spec))}


def _resume_store(path, layout, header, first, slots):
    """The records file ``path``, checked against this sweep (one line naming what differs)."""
    from flatdesign.simulation.sweep_records import RecordStore
    store = RecordStore.open(path, layout)
    try:
        got = store.header
        where = f"resume: {path}"
        if got.get("runs_total") != header["runs_total"]:
            raise ParameterError(f"{where}: expected --runs {got.get('runs_total')} (the runs these records are "
                                 f"for), got --runs {header['runs_total']}")
        for key, flag in (("seed", "--seed"), ("chunk", "--chunk"), ("fingerprint", "--design and spreads"),
                          ("spec", "spreads")):
            if got.get(key) != header[key]:
                raise ParameterError(f"{where}: expected the {key} of these records ({str(got.get(key))[:80]}), "
                                     f"got {str(header[key])[:80]}: give the same {flag} as the interrupted sweep")
        if (store.first, store.slots) != (first, slots):  # an edited header: its slots are not this sweep's runs
            raise ParameterError(f"{where}: expected slots for runs {first}..{first + slots - 1}, got runs "
                                 f"{store.first}..{store.first + store.slots - 1} in its header (edited?)")
        store.check_rows_belong()
    except BaseException:
        store.close()
        raise
    return store


def sweep(design, runs: int = SWEEP_DEFAULT_RUNS, seed: int = SWEEP_DEFAULT_SEED, spec: SweepSpec | None = None, chunk=None,
          workers: int | None = None, progress=None, substeps: int | None = None, keep_stride: int | None = None,
          indices=None, scheduler=None, records=None, resume=None, batch: int | None = None,
          scheduler_timeout: float | None = None) -> SweepResult:
    """Run the Monte Carlo sweep (or chunk ``(i, n)`` of it) on all cores, or on a Dask cluster.

    Every run executes in the compiled kernel (:func:`batch_job`), in batches
    of consecutive runs, so the records are bit-identical whichever way the
    sweep runs: in one call, on a cluster, chunked and merged, or resumed.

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
        Threads on this machine (default: the number of CPUs); ignored with ``scheduler``.
    progress : bool, optional
        tqdm bar with an ETA; default only when stderr is a terminal.
    substeps : int or None
        None (default): the plant's exact held-input flow when it declares one, else
        4 RK4 steps per sample; an integer: that many RK4 steps per sample. The
        accurate simulator's default too.
    keep_stride : int, optional
        Keep ``|e|`` and the path every ``keep_stride`` samples (for figures; memory per run).
    indices : iterable of int, optional
        Explicit run indices (overrides ``chunk``).
    scheduler : str or distributed.Client, optional
        Run the batches on a Dask cluster (:mod:`flatdesign.simulation.sweep_engine`; a client's
        scheduler gets a connection of the sweep's own, which reads results with msgpack only).
    records : path, optional
        Write the per-run records to this new file as the sweep goes
        (:mod:`flatdesign.simulation.sweep_records`): memory stays bounded,
        and an interrupted sweep keeps its finished runs.
    resume : path, optional
        Continue the records file of an interrupted sweep with the same
        design, spreads, seed, runs and chunk: only its missing runs run.
    batch : int, optional
        Runs per batch (a task on a cluster); default about half a second of work.
    scheduler_timeout : float, optional
        Seconds the scheduler has to answer, when connecting and at every call during the sweep
        (default :data:`~flatdesign.simulation.sweep_engine.SCHEDULER_TIMEOUT_S`).

    Returns
    -------
    SweepResult

    Raises
    ------
    flatdesign.errors.SweepInterrupted
        On Ctrl-C, after the running batches finished and were stored.
    flatdesign.errors.ParameterError
        Bad input, an unreachable scheduler, or runs that failed on the
        cluster (the others are kept in ``records``).
    """
    from flatdesign.simulation import sweep_engine
    from flatdesign.simulation.sweep_records import RecordStore
    spec = SweepSpec.from_design(design) if spec is None else spec
    if not isinstance(spec, SweepSpec):
        raise ParameterTypeError(f"spec: expected a SweepSpec, got {describe(spec)}")
    seed = check_int("seed", seed, 0, _SEED_MAX)
    runs = check_int("runs", runs, 1, MAX_RUNS)
    if chunk is not None:
        chunk = parse_chunk(chunk) if isinstance(chunk, str) else tuple(chunk)
        if len(chunk) != 2:
            raise ParameterError(f"chunk: expected (i, n) with 1 <= i <= n, got {chunk!r}")
        parse_chunk(f"{chunk[0]}/{chunk[1]}")
    if indices is not None:
        todo = [check_int(f"indices[{i}]", k, 0, runs - 1) for i, k in enumerate(indices)]
        first, slots = 0, np.arange(len(todo))
    else:
        todo = chunk_indices(runs, chunk)  # may be empty: more chunks than runs
        first, slots = todo.start, None
    if keep_stride is not None:
        keep_stride = check_int("keep_stride", keep_stride, 1)
    workers = check_int("workers", workers, 1) if workers is not None else (os.cpu_count() or 1)
    substeps = check_substeps(substeps)
    if records is not None and resume is not None:
        raise ParameterError("records: expected either a new records file or --resume of an old one, got both")
    start = time.perf_counter()
    base = _base_design(design, spec)
    fingerprint = design_fingerprint(base, spec, substeps)
    job = batch_job(design, seed, spec, substeps) if len(todo) else None
    layout = record_layout(job) if job is not None else {"index": ("<i8", 1), "bits": ("u1", 1)}
    header = _header(design, fingerprint, seed, runs, chunk, spec)
    n_slots = len(todo)
    if resume is not None:
        if indices is not None:
            raise ParameterError("resume: expected a sweep of whole runs or a chunk, got explicit indices")
        store = _resume_store(resume, layout, header, first, n_slots)
    elif records is not None and n_slots:
        store = RecordStore.create(records, layout, first, n_slots, header)
    else:
        store = RecordStore.memory(layout, first, n_slots, header)
    path = resume if resume is not None else records
    traces = [None] * n_slots if keep_stride else None
    try:
        if n_slots:
            index_of = np.asarray(todo)
            slot_of = np.arange(n_slots) if slots is None else slots
            done = store.done_mask()
            bad = store.flagged_but_invalid() if resume is not None else 0
            if bad:
                print(f"flatdesign: note: resume: {bad} records of {path} failed their checksum (a torn write "
                      "or an edit): they run again", file=sys.stderr)
            missing = ~done
            batch_size = _batch_size(job.samples, int(missing.sum()), workers, batch)
            batches = _batches(index_of[missing], slot_of[missing], batch_size)
            if progress is None:
                progress = sys.stderr.isatty()
            from tqdm import tqdm
            bar = tqdm(total=n_slots, initial=int(done.sum()), disable=not progress, desc="sweep", unit="run",
                       smoothing=0.05, dynamic_ncols=True)

            def store_batch(b, out):
                store.write(b.slot, _columns(job, out))
                if traces is not None:
                    for i in range(b.count):
                        tr = out.traces[i]
                        traces[b.slot + i] = (tr[:, 0].copy(), tr[:, 1:].copy())
                bar.update(b.count)
            job._struct()  # compile (or load) before any thread starts: a compiler error is one message
            try:
                if scheduler is None:
                    failed = sweep_engine.run_local(job, batches, store_batch, workers, keep_stride)
                else:
                    timeout = sweep_engine.SCHEDULER_TIMEOUT_S if scheduler_timeout is None else \
                        check_real("scheduler_timeout", scheduler_timeout, "s", positive=True)
                    client, owned = sweep_engine.connect(scheduler, timeout)
                    try:
                        failed = sweep_engine.run_dask(job, batches, store_batch, client, keep_stride, timeout)
                    except ParameterError as exc:  # a hung scheduler, a refused result: what is done is kept
                        if not path:
                            raise
                        raise ParameterError(f"{exc}; the {store.done_count()} runs finished before are in {path}: "
                                             f"--resume {path} runs the others") from None
                    finally:
                        if owned:
                            sweep_engine.close(client, timeout)
            except OutputPathError as exc:  # the records file could not be written (a full disk)
                total_done = store.done_count()
                raise OutputPathError(f"{exc}; the {total_done} runs finished before are in it: make room and "
                                      f"continue with --resume {path}") from None
            except SweepInterrupted:
                total_done = store.done_count()
                where = (f"; the {total_done} finished runs are in {path}: continue with --resume {path}"
                         if path else " (give --records FILE to keep the finished runs)")
                raise SweepInterrupted(f"interrupted after {total_done} of {n_slots} runs{where}",
                                       total_done, n_slots, path) from None
            finally:
                bar.close()
            if failed:
                lost = sorted((b.start, b.start + b.count - 1) for b in failed)
                shown = ", ".join(f"{a}..{b}" if b > a else f"{a}" for a, b in lost[:5]) + \
                    (", ..." if len(lost) > 5 else "")
                kept = (f"; the other runs are in {path}: --resume {path} runs the missing ones" if path
                        else " (give --records FILE to keep the finished runs)")
                raise ParameterError(f"scheduler: expected every batch to finish, got "
                                     f"{sum(b.count for b in failed)} runs missing ({shown}: their worker "
                                     f"failed or the cluster lost every worker){kept}")
    except BaseException:
        store.close()  # the file keeps what is done
        raise
    wall = time.perf_counter() - start
    trace_t = base.sample_times()[::keep_stride] if keep_stride else None
    limits = tuple(job.limits.tolist()) if job is not None else ()
    return SweepResult(design.name, fingerprint, seed, runs, chunk, store, wall, spec,
                       tuple(base.plant.physical_keys), limits, trace_t, traces)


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
CHUNK_RECORD_KEYS = ("index",) + RECORD_DRAWS + ("diverged",) + METRIC_NAMES
#: Metrics that are lists (one number per channel or per actuator).
LIST_METRICS = ("max_error_per_channel_m", "peak_actuators", "actuator_limits")
#: Longest state or parameter list a record may carry (far above any plant's).
_MAX_RECORD_LIST = 64
_BOOLEAN_KEYS = ("diverged", "settled", "actuator_limit_respected")
_SPEC_KEYS = tuple(f.name for f in dataclasses.fields(SweepSpec))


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
        if not _is_int(v) or not 0 <= v <= _SEED_MAX:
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
        ok = isinstance(v, list) and 0 < len(v) <= _MAX_RECORD_LIST and all(
            (x is None and rec["diverged"]) or (_is_number(x) and x >= 0) for x in v)
        if k == "actuator_limits":
            ok = ok and all(_is_number(x) and x > 0 for x in v)
        if not ok and not (v is None and rec["diverged"] and k != "actuator_limits"):
            raise ParameterError(f"{run}: {k}: expected a list of finite numbers >= 0, got {_got(v)}")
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


def _check_chunk(chunk, name) -> list:
    """Validate one chunk (a :meth:`SweepResult.to_dict`, e.g. read from a file) and return its records.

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
                          ("seed", "an integer in 0..2**63-1", lambda v: _is_int(v) and 0 <= v <= _SEED_MAX),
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
    seed = check_int("seed", seed, 0, _SEED_MAX)
    runs = check_int("runs", runs, 1, MAX_RUNS)
    k = check_int("verify", k, 1, runs)
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(VERIFY_SPAWN_KEY,)))
    return sorted(int(i) for i in rng.choice(runs, size=k, replace=False))


def _close(a, b) -> bool:
    return abs(a - b) <= VERIFY_RTOL * max(abs(a), abs(b)) + VERIFY_ATOL


def _verify_run(design, spec, seed, record, where):
    """Replay ``record``'s run in the accurate simulator; raise naming the run and the first key that differs."""
    from flatdesign.simulation.metrics import simulation_metrics
    index = record["index"]
    run = f"{where}: run {index}"
    sample = sample_run(_base_design(design, spec), seed, index, spec)
    drawn = {"initial_state": list(sample.initial_state), "plant": dict(sample.plant),
             "noise_seed": sample.noise_seed, "disturbance_seed": sample.disturbance_seed}
    for key, value in drawn.items():
        if record[key] != value:
            raise ParameterError(f"{run}: {key}: expected {value!r} (drawn from seed {seed}), got "
                                 f"{_got(record[key])} in the record: its seed or run index was relabelled")
    _, result = replay(design, seed, index, spec)
    replayed = dict(simulation_metrics(result), diverged=not bool(np.all(np.isfinite(result.state))))
    for key in ("diverged",) + METRIC_NAMES:
        want, got = replayed[key], record[key]
        if key in LIST_METRICS:
            same = isinstance(got, list) and len(got) == len(want) and all(
                g is not None and _close(float(w), float(g)) for w, g in zip(want, got))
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


def merge_chunks(chunks, names=None, verify: int = 0, design=None, progress=None) -> dict:
    """Merge chunk results (``SweepResult`` or their :meth:`~SweepResult.to_dict`) into one summary.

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
    >>> d, spec = load_design("default"), SweepSpec(duration=5.0)
    >>> parts = [sweep(d, runs=3, seed=0, spec=spec, chunk=(i, 2), progress=False) for i in (1, 2)]
    >>> merge_chunks(parts)["runs"]
    3
    >>> merge_chunks(parts, verify=1, design=d)["verified_runs"]
    [1]
    """
    dicts = [c.to_dict() if isinstance(c, SweepResult) else c for c in chunks]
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
    from flatdesign.simulation.design import Design
    if not isinstance(design, Design):
        raise ParameterTypeError(f"design: expected the Design the parts were made from (needed by verify), "
                                 f"got {describe(design)}")
    if k > total:
        raise ParameterError(f"verify: expected at most runs_total = {total} runs to replay, got {k}")
    spec = _spec_of(dicts[0], f"merge: {names[0]}")
    for d, n in zip(dicts[1:], names[1:]):
        if d.get("spec") != dicts[0].get("spec"):
            raise ParameterError(f"merge: expected one spec across chunks, got different ones in {names[0]} and {n}")
    expected = design_fingerprint(_base_design(design, spec), spec)
    if expected != dicts[0]["fingerprint"]:
        raise ParameterError(f"merge: verify: the parts' fingerprint {dicts[0]['fingerprint']} is not that of "
                             f"design {design.name!r} with the parts' spec ({expected}): give the --design the "
                             "parts were made from")
    by_index = {r["index"]: r for r in records}
    indices = verify_indices(seed, total, k)
    if progress is None:
        progress = sys.stderr.isatty()
    from tqdm import tqdm
    for index in tqdm(indices, disable=not progress, desc="verify", unit="run"):
        _verify_run(design, spec, seed, by_index[index], f"merge: {owner[index]}")
    return indices
