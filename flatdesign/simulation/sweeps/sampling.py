"""What run ``k`` of a sweep is: its random draws, its design, its kernel job, its replay.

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
  changes), else Gaussian with the :class:`~flatdesign.simulation.sweeps.spec.SweepSpec`'s
  standard deviations.

Run ``k`` is therefore a :class:`~flatdesign.simulation.design.Design` of its
own (:func:`run_design`), which the accurate simulator replays exactly
(:func:`replay`). The compiled kernel computes the same runs in batches
(:func:`batch_job`, :class:`~flatdesign.simulation.fast_kernel.BatchJob`):
the draws above, the noise and disturbance samples and the metrics of
:func:`flatdesign.simulation.metrics.tracking_metrics` in C, bit-identical
to :func:`sample_run`, ``MeasurementNoise.samples`` and
``Disturbance.samples``. :func:`design_fingerprint` names everything that
determines a run; records of one fingerprint are resumed and merged together.

Examples
--------
>>> from flatdesign.simulation.design import load_design
>>> d = load_design("default")
>>> sample_run(d, 0, 5) == sample_run(d, 0, 5)
True
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
from dataclasses import dataclass

import numpy as np

from flatdesign import registry
from flatdesign.errors import ParameterError, ParameterTypeError, describe
from flatdesign.limits import DEFAULT_ANGLE_NOISE_RAD, DEFAULT_POSITION_NOISE_M, SEED_MAX
from flatdesign.simulation.fast_kernel import (
    DIST_FILTERED,
    DIST_TABLE,
    DIST_WHITE,
    BatchJob,
    FastKernel,
    _structure,
    batch_fields,
    kernel_revision,
    kernel_source,
)
from flatdesign.simulation.metrics import SETTLING_TOLERANCE_M, tracking_metrics
from flatdesign.simulation.noise import Disturbance, MeasurementNoise, butterworth_stationary
from flatdesign.simulation.sweeps.spec import SPREADS, SweepSpec, check_sizes, job_spreads
from flatdesign.validation import check_int, check_real, check_substeps

__all__ = ["RunSample", "run_seed_sequence", "sample_run", "base_design", "run_design", "batch_job", "replay",
           "design_fingerprint"]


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
            object.__setattr__(self, key, check_int(f"sample.{key}", getattr(self, key), 0, SEED_MAX))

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
    noise_seed, dist_seed = (int(v) for v in rng.integers(0, SEED_MAX, size=2))
    return RunSample(int(index), tuple(float(v) for v in x), values, noise_seed, dist_seed)


def base_design(design, spec):
    """``design`` with the spec's ``duration``, where it sets one: the design every run of the sweep starts from."""
    if spec.duration is None:
        return design
    return dataclasses.replace(design, duration=spec.duration)


def _check_spread_sizes(design, spec):
    """The spec's spreads of several values fit the plant (:func:`~flatdesign.simulation.sweeps.spec.check_sizes`)."""
    plant = design.model.plant
    check_sizes({key: getattr(spec, key) for key in SPREADS}, tuple(s.name for s in plant.state),
                len(plant.flat_output), hint=lambda row: f" ({row.flag} or [sweep] {row.key})")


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
    spec = SweepSpec.from_design(design) if spec is None else spec
    design = base_design(design, spec)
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
    spec = SweepSpec.from_design(design) if spec is None else spec
    if not isinstance(spec, SweepSpec):
        raise ParameterTypeError(f"spec: expected a SweepSpec, got {describe(spec)}")
    seed = check_int("seed", seed, 0, SEED_MAX)
    substeps = check_substeps(substeps)
    base = base_design(design, spec)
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
                    SETTLING_TOLERANCE_M, job_spreads(spec),
                    base.initial.plant_state(), config.initial_state(base.initial.prolongation()),
                    base.plant.vector, base.inner.ranges(base.plant.vector), _structure(config), noise_std, mode,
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
    from flatdesign.simulation.simulator import simulate  # SymPy and CasADi: only a replay; the C kernel needs neither
    spec = SweepSpec.from_design(design) if spec is None else spec
    sample = sample_run(design, seed, index, spec)
    return sample, simulate(run_design(design, sample, spec), plant_params=sample.plant)


def design_fingerprint(design, spec: SweepSpec, substeps: int | None = None) -> str:
    """Short hash of everything that determines a run (chunks must agree on it); the same in every process.

    It covers the plant (by name, and a plant file by its bytes), every value of the design and the spec,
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
    from flatdesign.simulation.simulator import plant_integrator  # SymPy and CasADi: only the fingerprint
    source = registry.source_of(design.model)  # a plant file's bytes: an edited file is another sweep
    parts = [design.model.name, source.sha256 if source is not None else "", repr(design.plant.values),
             repr(design.reference), repr(design.controller),
             repr(design.initial.values), repr(design.duration), repr(design.disturbance), repr(design.noise),
             design.name, design.description, repr(design.sweep), repr(spec), plant_integrator(design.model, substeps),
             kernel_revision()]
    return hashlib.sha256("\0".join(parts).encode()).hexdigest()[:16]


class _Runner:
    """One run at a time through :class:`~flatdesign.simulation.fast_kernel.FastKernel` and Python's own noise,
    disturbance and metrics: the reference the batch kernel is tested against."""

    def __init__(self, design, spec, substeps):
        self.design = base_design(design, spec)
        self.spec = spec
        self.t = self.design.sample_times()
        self.ref = self.design.reference_vector(self.t)
        self.kernel = FastKernel(self.design.controller_config(), substeps)
        self.flat = [self.design.model.plant.state.index(c) for c in self.design.model.plant.flat_output]
        self.limits = self.design.inner.ranges(self.design.plant.vector)
        ranges = self.design.inner.monitored_ranges(self.design.plant.vector)
        self.monitored = None if ranges is None else (ranges, self.design.inner.monitored_names)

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
        metrics = tracking_metrics(self.t, error, out.actuators, out.flags[:, 0] > 0.5, self.limits,
                                   monitored=out.monitored, monitored_limits=self.monitored)
        record = {"index": sample.index, "initial_state": list(sample.initial_state), "plant": dict(sample.plant),
                  "noise_seed": sample.noise_seed, "disturbance_seed": sample.disturbance_seed,
                  "diverged": out.failed_at is not None}
        record.update(metrics)
        trace = None
        if keep_stride:
            trace = (np.linalg.norm(error[::keep_stride], axis=1).astype(np.float32),
                     out.states[:n:keep_stride][:, self.flat[:2]].astype(np.float32))
        return record, trace

