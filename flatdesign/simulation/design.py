"""Designs: plant and its parameters, reference, outer loop, initial state, disturbances.

A design is a tree of frozen dataclasses, each validated in ``__post_init__``
(a bad value raises :class:`~flatdesign.errors.ParameterError` naming its key
path, e.g. ``reference.radius``), so ``dataclasses.replace`` on any node gives
a valid design or a clear error. Designs are written as TOML; every key is
shown, commented, in the built-in designs (``flatdesign/designs/*.toml``)::

    name = "example"                     # letters, digits, _ . - (it names files and reaches C comments)
    duration = 300.0                     # s
    [plant]
    model = "..."                        # a plant of flatdesign.registry (flatdesign derive --plant NAME), or
    # file = "my_plant.py"               # a plant file defining MODEL, relative to this file (its code runs as you)
    mass = 0.5                           # the plant's parameters and actuator limits, by TOML key
    force_max = 0.5
    [reference]
    type = "circle"                      # circle | lemniscate | line | waypoints | spline | composite |
                                         # rest_to_rest (flatdesign.simulation.references)
    radius = 1.5
    [controller]
    type = "pid"                         # pd | pid | tf | polynomial | chain | poles
                                         # (flatdesign.simulation.controller_types.LOOP_TYPES)
    kp = 27.0
    ki = 27.0
    kd = 9.0
    sample_time = 0.01                   # s
    [initial]                            # the plant's initial keys (flatdesign.registry.get(<model>).initial)
    position = [1.3, -0.2]               # e.g. some states, by their key
    velocity = [0.0, 0.3]
    [disturbance]                        # optional: none | constant | step | gaussian, per flat-output channel
    [measurement_noise]                  # optional: std per plant state component, seed
    [sweep]                              # optional: the random spreads of `flatdesign sweep` (SweepSpreads,
                                         # one per row of flatdesign.limits.SWEEP_SPREADS)
    position_offset_m = 0.3              # m: initial position offsets uniform in a disc of this radius
    heading_offset_rad = 0.5             # rad: initial angles uniform within +-this
    parameter_mismatch = 0.1             # plant's physical parameters uniform within +-10 % of the model's
    noise_std = [0.002, 0.002, 0.005]    # measurement noise per plant state (used if the design has none)
    disturbance_std = 0.02               # command disturbance per channel (used if the design has none)
    duration = 200.0                     # s per run (default: the design's duration)

A design without a ``[plant]`` table but with an older table a plant claims
(``PlantExtras.legacy_tables``: the article's robot claims ``[robot]``, with its
three parameters) is that plant, as designs were written before plants had names.

:func:`load_design` reads a file path or a built-in name (the file's bytes
and text come from :mod:`flatdesign.simulation.design_file`, which also
writes designs back: :func:`~flatdesign.simulation.design_file.dump_design`;
:func:`read_design` keeps the bytes it parsed); unknown keys,
missing gains, wrong types and non-physical values raise
:class:`~flatdesign.errors.DesignFileError` naming the key. The loader also
rejects an outer loop whose *sampled* error dynamics are unstable at its
``sample_time``, naming ``controller.sample_time``. A run's memory is bounded
(:data:`MAX_RUN_BYTES`); a longer ``duration`` is refused before anything runs.

Examples
--------
>>> d = load_design("default")
>>> d.plant.wheel_radius, d.controller.sample_time
(0.033, 0.01)
>>> import dataclasses
>>> d2 = dataclasses.replace(d, initial=d.initial.replace(speed=0.0))
>>> d2.initial.speed
0.0
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from flatdesign import files, registry
from flatdesign.control.controller import DEFAULT_JUMP_MARGIN, ControllerConfig, command_authority
from flatdesign.control.inner_loop import inner_loop
from flatdesign.errors import DesignFileError, FlatdesignError, ParameterError, ParameterTypeError, describe
from flatdesign.simulation.controller_types import CONTROLLER_TYPES, LOOP_TYPES, SAMPLE_TIME_RANGE, OuterLoopSpec
from flatdesign.simulation.design_file import BUILTIN_DESIGNS, DesignSource, builtin_design_text, read_design_source
from flatdesign.simulation.noise import DISTURBANCE_TYPES, Disturbance, MeasurementNoise
from flatdesign.simulation.references import Reference, reference_from_table
from flatdesign.simulation.sweeps.spec import SPREADS, SweepSpreads, check_sizes
from flatdesign.symbolic.derivation import derive_model
from flatdesign.symbolic.plant import PlantModel
from flatdesign.validation import check_name, check_real, check_text, check_vector

__all__ = ["PlantParameters", "OuterLoopSpec", "InitialState", "Disturbance", "MeasurementNoise", "Design",
           "load_design", "read_design", "LoadedDesign", "design_from_dict", "builtin_design_text", "BUILTIN_DESIGNS",
           "CONTROLLER_TYPES", "SAMPLE_TIME_RANGE", "MAX_RUN_BYTES", "run_bytes", "SweepSpreads"]

#: Memory one simulated run may need (its recorded signals); the docs promise runs under 1 GiB.
MAX_RUN_BYTES = 2**30
#: Multiple of the reference's peak flat-output speed used as the plausibility check's speed
#: bound when the plant declares none (``PlantExtras.flat_speed_bound``).
SPEED_BOUND_FACTOR = 3.0


# --------------------------------------------------------------------------- plant parameters

@dataclass(frozen=True)
class PlantParameters:
    """The plant model and the values of its parameters (TOML key -> value), each within its plausible range.

    Attribute access by TOML key: ``design.plant.<key>``.
    """

    model: PlantModel
    values: dict

    def __post_init__(self):
        model = registry.get(self.model)
        object.__setattr__(self, "model", model)
        if not isinstance(self.values, dict):
            raise ParameterTypeError(f"plant: expected a table of parameters, got {describe(self.values)}")
        keys = [p.key for p in model.parameters]
        for key in self.values:
            if key not in keys:
                close = difflib.get_close_matches(key, keys, n=1)
                hint = f"; did you mean {close[0]!r}?" if close else ""
                raise DesignFileError(f"plant.{key}: unknown parameter of plant {model.name!r} "
                                      f"(parameters: {', '.join(keys)}){hint}")
        checked = {}
        for p in model.parameters:
            if p.key not in self.values:
                raise DesignFileError(f"plant.{p.key}: missing key (plant {model.name!r} needs {', '.join(keys)})")
            checked[p.key] = check_real(f"plant.{p.key}", self.values[p.key], p.unit, positive=True,
                                        within=p.plausible, reason=p.reason)
        object.__setattr__(self, "values", checked)

    def __getattr__(self, key):
        values = self.__dict__.get("values")
        if values is not None and key in values:
            return values[key]
        raise AttributeError(key)

    @property
    def vector(self) -> np.ndarray:
        """The values in the order of ``FlatPlant.parameters`` (what the CasADi functions take)."""
        return np.array([self.values[k] for k in self.model.parameter_keys])

    @property
    def physical_keys(self) -> tuple:
        """Keys of the physical parameters (not the actuator limits): those a sweep may mismatch."""
        return tuple(p.key for p in self.model.parameters if p.kind == "physical")

    def replace(self, **values) -> PlantParameters:
        """A copy with some values changed."""
        return PlantParameters(self.model, {**self.values, **values})


# --------------------------------------------------------------------------- initial state

@dataclass(frozen=True)
class InitialState:
    """The initial values of the prolonged system: the plant's ``[initial]`` keys (``position``, ``speed``, ...).

    Attribute access by key (``design.initial.speed``; a single value comes
    back as a number, several as a tuple). States no key sets start at 0.
    """

    model: PlantModel
    values: dict

    def __post_init__(self):
        model = registry.get(self.model)
        object.__setattr__(self, "model", model)
        if not isinstance(self.values, dict):
            raise ParameterTypeError(f"initial: expected a table, got {describe(self.values)}")
        spec = {item.key: item for item in model.initial}
        for key in self.values:
            if key not in spec:
                raise DesignFileError(f"initial.{key}: unknown key of plant {model.name!r} "
                                      f"(allowed: {', '.join(spec)})")
        checked = {}
        for key, item in spec.items():
            if key not in self.values:
                if item.required:
                    raise DesignFileError(f"initial.{key}: missing key ({len(item.symbols)} numbers in {item.unit})")
                continue
            value = self.values[key]
            if len(item.symbols) == 1 and not hasattr(value, "__len__"):
                value = (value,)
            checked[key] = check_vector(f"initial.{key}", value, len(item.symbols), item.unit,
                                        within=(-1e7, 1e7), reason="an initial value within 10^7 SI units")
        object.__setattr__(self, "values", checked)

    def __getattr__(self, key):
        values = self.__dict__.get("values")
        if values is not None:
            model = self.__dict__.get("model")
            spec = {item.key: item for item in model.initial} if model is not None else {}
            if key in spec:
                value = values.get(key, (0.0,) * len(spec[key].symbols))
                return value[0] if len(value) == 1 else value
        raise AttributeError(key)

    def replace(self, **values) -> InitialState:
        """A copy with some keys changed (``initial.replace(speed=0.0)``)."""
        return InitialState(self.model, {**self.values, **values})

    def with_plant_state(self, x) -> InitialState:
        """A copy whose plant-state entries are ``x`` (``FlatPlant.state`` order); prolongation states kept."""
        state = dict(zip(self.model.plant.state, (float(v) for v in x)))
        values = dict(self.values)
        for item in self.model.initial:
            if any(s in state for s in item.symbols):
                old = dict(zip(item.symbols, self.values.get(item.key, (0.0,) * len(item.symbols))))
                values[item.key] = tuple(state.get(s, old[s]) for s in item.symbols)
        return InitialState(self.model, values)

    def _vector(self, symbols) -> np.ndarray:
        out = dict.fromkeys(symbols, 0.0)
        for item in self.model.initial:
            for s, v in zip(item.symbols, self.values.get(item.key, ())):
                if s in out:
                    out[s] = v
        return np.array([out[s] for s in symbols], dtype=float)

    def plant_state(self) -> np.ndarray:
        """Initial plant state ``x(0)`` in ``FlatPlant.state`` order."""
        return self._vector(self.model.plant.state)

    def prolongation(self) -> np.ndarray:
        """Initial prolongation states ``zeta(0)`` in ``FlatPlant.prolongations`` order."""
        return self._vector(tuple(p.state for p in self.model.plant.prolongations))

    def notes(self) -> list:
        """Unit-sanity notes: an angle above ``2 pi`` in magnitude is likely degrees."""
        out = []
        angles = set(self.model.plant.angles)
        for item in self.model.initial:
            for s, v in zip(item.symbols, self.values.get(item.key, ())):
                if s in angles and abs(v) > 2 * math.pi:
                    out.append(f"initial.{item.key}: the angle {s.name} = {v:g} rad is more than 2 pi; "
                               f"did you mean degrees ({math.radians(v):.6g} rad)?")
        return out


# --------------------------------------------------------------------------- the design

def run_bytes(model: PlantModel, n_samples: int, reference_size: int) -> int:
    """Memory (bytes) a simulated run of ``n_samples`` needs: every recorded and input signal, float64.

    Counted per sample: plant state, reference, actuators, flags, command,
    prolongation states, error, noise and disturbance, each recorded once and
    held about three times over (inputs, CasADi's horizon buffers, results).
    """
    plant = model.plant
    n_x, m = len(plant.state), len(plant.flat_output)
    per_sample = (2 * n_x + reference_size + 2 * len(plant.actuator_inputs) + 3 + 3 * m
                  + len(plant.prolongations) + 8)
    return int(n_samples * per_sample * 8 * 3)


@dataclass(frozen=True)
class Design:
    """One closed-loop scenario; see the module docstring for the TOML layout.

    Validated on creation against its plant: the outer loop's order must be
    the plant's relative degree, the reference must have one component per
    flat output, the noise one standard deviation per plant state, the
    recorded run must fit in :data:`MAX_RUN_BYTES`, and the initial
    prolongation states must be within what the actuators can deliver.

    Parameters
    ----------
    plant : PlantParameters
        The plant model and its parameter values (physical ones and actuator limits, SI).
    reference : flatdesign.simulation.references.Reference
        The flat-output path ``y_d(t)``; it is asked for ``r + 1`` continuous derivatives.
    controller : OuterLoopSpec
        The outer loop ``G``, its sample time (s) and discretization.
    initial : InitialState
        The plant's initial state, by the plant's initial keys.
    duration : float
        Simulated time (s), at least one sample time.
    disturbance : flatdesign.simulation.noise.Disturbance, optional
        Disturbance added to the command, per flat-output channel (default none).
    noise : flatdesign.simulation.noise.MeasurementNoise, optional
        Measurement noise per plant state (default none).
    name : str
        Letters, digits, ``_ . -``: it names files and reaches C comments.
    description : str
        One line for listings and reports.
    sweep : SweepSpreads, optional
        The random spreads of ``flatdesign sweep`` (default :class:`SweepSpreads`).

    Raises
    ------
    flatdesign.errors.ParameterError
        A value that does not fit the plant, named by its key path.
    flatdesign.errors.ParameterTypeError
        A field of the wrong type.

    Examples
    --------
    >>> import dataclasses
    >>> d = load_design("default")
    >>> dataclasses.replace(d, duration=10.0).n_samples
    1001
    >>> dataclasses.replace(d, duration=0.001)  # doctest: +IGNORE_EXCEPTION_DETAIL
    Traceback (most recent call last):
    flatdesign.errors.ParameterError: duration: expected at least one sample time (0.01 s), got 0.001
    """

    plant: PlantParameters
    reference: Reference
    controller: OuterLoopSpec
    initial: InitialState
    duration: float = 300.0
    disturbance: Disturbance | None = None
    noise: MeasurementNoise | None = None
    name: str = "custom"
    description: str = ""
    sweep: SweepSpreads | None = None

    def __post_init__(self):
        for key, cls in (("plant", PlantParameters), ("reference", Reference), ("controller", OuterLoopSpec),
                         ("initial", InitialState)):
            if not isinstance(getattr(self, key), cls):
                raise ParameterTypeError(f"{key}: expected a {cls.__name__}, got {describe(getattr(self, key))}")
        model = self.plant.model
        if self.initial.model is not model:
            raise ParameterError(f"initial: expected the initial state of plant {model.name!r}, "
                                 f"got one of {self.initial.model.name!r}")
        D = derive_model(model)
        m, r = len(model.plant.flat_output), D.relative_degrees[0]
        if self.controller.order != r:
            raise ParameterError(f"controller: expected an outer loop of order {r} (plant {model.name!r} has "
                                 f"relative degree {r}), got order {self.controller.order}")
        if self.reference.dimension != m:
            raise ParameterError(f"reference: expected a path of {m} flat-output components (plant "
                                 f"{model.name!r}), got {self.reference.dimension}")
        # the feedforward uses y_d^(r); r + 1 continuous derivatives keep the actuator commands C^1
        object.__setattr__(self, "reference", self.reference.with_continuity(r + 1))
        disturbance = self.disturbance if self.disturbance is not None else Disturbance(channels=m)
        noise = self.noise if self.noise is not None else MeasurementNoise(states=len(model.plant.state))
        if not isinstance(disturbance, Disturbance) or disturbance.channels != m:
            raise ParameterError(f"disturbance: expected a Disturbance on {m} channels, got {describe(disturbance)}")
        if not isinstance(noise, MeasurementNoise) or len(noise.std) != len(model.plant.state):
            raise ParameterError(f"measurement_noise.std: expected {len(model.plant.state)} values (one per plant "
                                 f"state {', '.join(s.name for s in model.plant.state)}), got {describe(noise)}")
        object.__setattr__(self, "disturbance", disturbance)
        object.__setattr__(self, "noise", noise)
        spreads = self.sweep if self.sweep is not None else SweepSpreads()
        if not isinstance(spreads, SweepSpreads):
            raise ParameterTypeError(f"sweep: expected a SweepSpreads, got {describe(spreads)}")
        check_sizes(spreads.given(), tuple(s.name for s in model.plant.state), m, "sweep.")
        object.__setattr__(self, "sweep", spreads)
        object.__setattr__(self, "name", check_name("name", self.name))
        object.__setattr__(self, "description", check_text("description", self.description))
        Ts = self.controller.sample_time
        object.__setattr__(self, "duration", check_real("duration", self.duration, "s", positive=True))
        if self.duration < Ts:
            raise ParameterError(f"duration: expected at least one sample time ({Ts} s), got {self.duration}")
        samples = self.duration / Ts
        need = run_bytes(model, int(min(samples, 1e15)) + 1, (r + 1) * m)
        if need > MAX_RUN_BYTES:
            longest = (MAX_RUN_BYTES / run_bytes(model, 1, (r + 1) * m) - 1) * Ts
            raise ParameterError(f"duration: expected a run that fits in {MAX_RUN_BYTES / 2**30:g} GiB "
                                 f"(duration <= {longest:.6g} s at sample_time = {Ts} s), got {self.duration:g} s "
                                 f"({samples:.3g} samples, about {need / 2**30:.3g} GiB)")
        zeta0 = self.initial.prolongation()
        bounds = self.controller_bounds()
        for s, v in zip((p.state for p in model.plant.prolongations), zeta0):
            if s in bounds and abs(v) > bounds[s] * (1 + 1e-12):
                raise ParameterError(f"initial: {s.name} = {v:g} is beyond what the actuators can deliver "
                                     f"(|{s.name}| <= {bounds[s]:.6g}); start within the limits")

    # ------------------------------------------------------------------ derived views

    @property
    def model(self) -> PlantModel:
        return self.plant.model

    @property
    def robot(self) -> PlantParameters:
        """The plant's parameters (the name older code and designs use)."""
        return self.plant

    @property
    def inner(self):
        return inner_loop(self.model)

    @property
    def order(self) -> int:
        return self.controller.order

    def controller_bounds(self) -> dict:
        """Prolongation state -> bound of the plant input it carries (what the actuators can deliver)."""
        return self.inner.carried_input_bounds(self.plant.vector)

    @property
    def direction(self) -> int:
        """Driving direction: the controller's ``direction`` or the sign of the initial guarded quantity."""
        if self.controller.direction is not None:
            return self.controller.direction
        guard = self.model.plant.guard
        if guard is None:
            return 1
        value = dict(zip(self.model.plant.state, self.initial.plant_state()))
        value.update(zip((p.state for p in self.model.plant.prolongations), self.initial.prolongation()))
        return -1 if value.get(guard.quantity, 0.0) < 0 else 1

    @property
    def n_samples(self) -> int:
        return int(round(self.duration / self.controller.sample_time)) + 1

    def sample_times(self) -> np.ndarray:
        return np.arange(self.n_samples) * self.controller.sample_time

    def reference_vector(self, t=None) -> np.ndarray:
        """The controller's ``ref`` input at ``t`` (default: every sample), ``(N, (r + 1) m)``."""
        return self.reference.vector(self.sample_times() if t is None else t, self.order)

    @cached_property
    def flat_speed_bound(self) -> float:
        """Speed bound of the plausibility check: the plant's, the design's, or a multiple of the reference's."""
        bound = self.model.extras.flat_speed_bound
        if bound is not None:
            return float(bound(self.plant.values))
        if self.controller.speed_bound is not None:
            return self.controller.speed_bound
        jet = self.reference.jet(self.sample_times()[:: max(1, self.n_samples // 2000)], 1)
        return SPEED_BOUND_FACTOR * float(np.max(np.linalg.norm(jet[:, 1, :], axis=1)))

    @cached_property
    def jump_margin(self) -> float:
        """Margin of the plausibility check: ``controller.max_measurement_jump`` or the controller's default."""
        return self.controller.max_measurement_jump or DEFAULT_JUMP_MARGIN

    @cached_property
    def integral_limit(self) -> float | None:
        """Bound on the outer-loop state's share of the command: the design's, or the command authority.

        The default is :func:`~flatdesign.control.controller.command_authority`
        along the design's reference (16 samples): the largest command change
        the actuators can realize around it; integrating beyond that can only
        wind up. ``None`` where it is unbounded (e.g. no regular sample).
        """
        if self.controller.integral_limit is not None:
            return self.controller.integral_limit
        t = np.linspace(0.0, self.duration, 16)
        limit = command_authority(self._controller_config(None), self.reference_vector(t))
        return limit if math.isfinite(limit) and limit > 0 else None

    def _controller_config(self, integral_limit):
        return ControllerConfig(self.model, tuple(self.plant.vector), self.controller.discrete,
                                guard_floor=self.controller.guard_floor, direction=self.direction,
                                flat_speed_bound=self.flat_speed_bound, jump_margin=self.jump_margin,
                                integral_limit=integral_limit)

    def controller_config(self):
        """The :class:`~flatdesign.control.controller.ControllerConfig` of this design.

        The controller's plant parameters, the outer loop discretized at the
        design's sample time, the guard floor and direction, and the
        plausibility and integral bounds the design implies.

        Returns
        -------
        flatdesign.control.controller.ControllerConfig

        Examples
        --------
        >>> config = load_design("default").controller_config()
        >>> config.sample_time, config.ranges.high
        (0.01, (6.67, 6.67))
        """
        return self._controller_config(self.integral_limit)

    def notes(self) -> list:
        """Unit-sanity notes (not errors): likely degrees, heading noise above 0.5 rad, reference joints."""
        out = list(self.initial.notes()) + list(self.reference.notes(self.order + 1))
        angles = set(self.model.plant.angles)
        for s, std in zip(self.model.plant.state, self.noise.std):
            if s in angles and std > 0.5:
                out.append(f"measurement_noise.std: {std:g} rad on {s.name} is more than 0.5 rad; "
                           f"did you mean degrees ({math.radians(std):.6g} rad)?")
        return out


# --------------------------------------------------------------------------- TOML loading

_TOP = {"name", "description", "duration", "plant", "reference", "controller", "initial",
        "disturbance", "measurement_noise", "sweep"}
_CONTROLLER_COMMON = {"type", "sample_time", "discretization", "guard_floor", "u_min", "direction",
                      "max_measurement_jump", "speed_bound", "integral_limit"}
_DISTURBANCE_KEYS = {"none": set(), "constant": {"value"}, "step": {"value", "time"},
                     "gaussian": {"std", "seed", "bandwidth_hz"}}


def _table(data, key, required=True):
    if key not in data:
        if required:
            raise DesignFileError(f"{key}: missing table [{key}]")
        return {}
    value = data[key]
    if not isinstance(value, dict):
        raise DesignFileError(f"{key}: expected a table, got {describe(value)}")
    return value


def _check_keys(table, allowed, where):
    for key in table:
        if key not in allowed:
            close = difflib.get_close_matches(str(key), sorted(allowed), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise DesignFileError(f"{where + '.' if where else ''}{key}: unknown key "
                                  f"(allowed: {', '.join(sorted(allowed))}){hint}")


def _plant_file(value, base: Path | None):
    """The model of ``[plant] file``: a path relative to the design file's directory (or absolute)."""
    if not isinstance(value, str) or value == "":
        raise DesignFileError(f"plant.file: expected the path of a Python file defining MODEL (relative to the "
                              f"design file), got {describe(value)}")
    path = Path(value)
    if not path.is_absolute() and base is not None:
        path = base / path
    try:
        return registry.load_file(path, "plant.file")
    except FlatdesignError as exc:
        raise DesignFileError(str(exc)) from None


def _plant(data, base: Path | None = None) -> PlantParameters:
    if "plant" in data:
        table = dict(_table(data, "plant"))
        for model in map(registry.get, registry.names(installed=False)):
            for name in model.extras.legacy_tables or {}:
                if name in data:
                    raise DesignFileError(f"{name}: expected either [plant] or the older [{name}] table, got both")
        name, file = table.pop("model", None), table.pop("file", None)
        if name is not None and file is not None:
            raise DesignFileError(f"plant: expected either model (a plant's name) or file (a plant file), "
                                  f"got both ({describe(name)} and {describe(file)})")
        if file is not None:
            return PlantParameters(_plant_file(file, base), table)
        if name is None:
            raise DesignFileError(f"plant.model: missing key (one of {', '.join(registry.names())}; "
                                  f"{registry.PLANT_FILE_HINT})")
        try:
            model = registry.get(name)
        except FlatdesignError as exc:
            raise DesignFileError(f"plant.model: {exc}".replace("plant.model: plant: ", "plant.model: ")) from None
        return PlantParameters(model, table)
    claimed = [(key, model) for model in map(registry.get, registry.names(installed=False))
               for key in model.extras.legacy_tables or {} if key in data]
    if claimed:
        name, model = claimed[0]
        table = _table(data, name)
        legacy = model.extras.legacy_tables[name]
        _check_keys(table, set(legacy), name)
        for key in legacy:
            if key not in table:
                raise DesignFileError(f"{name}.{key}: missing key")
        try:
            return PlantParameters(model, dict(table))
        except FlatdesignError as exc:  # name the table the file has
            raise DesignFileError(str(exc).replace("plant.", f"{name}.", 1)) from None
    raise DesignFileError(f"plant: missing table [plant] (with model = one of {', '.join(registry.names())})")


def _controller(data, order) -> OuterLoopSpec:
    table = dict(_table(data, "controller"))
    kind = table.get("type", "pd")
    if kind not in LOOP_TYPES:
        raise DesignFileError(f"controller.type: expected one of {tuple(LOOP_TYPES)}, got {describe(kind)}")
    required, optional = LOOP_TYPES[kind].table_keys()
    _check_keys(table, set(required) | set(optional) | _CONTROLLER_COMMON, "controller")
    for key in required:
        if key not in table:  # a missing gain must not silently become 0
            raise DesignFileError(f"controller.{key}: missing key (type {kind!r} needs {', '.join(required)})")
    if "u_min" in table:
        if "guard_floor" in table:
            raise DesignFileError("controller.u_min: expected either guard_floor or its older name u_min, got both")
        table["guard_floor"] = table.pop("u_min")
    table.pop("type", None)
    controller = OuterLoopSpec(type=kind, order=order, **table)
    rho, stable = controller.sampled_stability
    if not stable:
        cert = controller.certificate
        if not cert.criterion1:  # no sample time can fix a loop that is unstable in continuous time
            raise DesignFileError(f"controller: the continuous error dynamics s^{order} - G are unstable "
                                  f"(Criterion 1: {cert.criterion1_reason}); change the gains (flatdesign check)")
        raise DesignFileError(f"controller.sample_time: the sampled error dynamics are unstable at "
                              f"{controller.sample_time} s ({controller.discretization}): spectral radius "
                              f"{rho:.6g} >= 1; reduce the sample time or the gains")
    return controller


def design_from_dict(data: dict, source: str = "<dict>", base: Path | None = None) -> Design:
    """Build a :class:`Design` from parsed TOML; errors are :class:`DesignFileError`.

    Parameters
    ----------
    data : dict
        The tables of a design file (module docstring), as :mod:`tomllib` returns them.
    source : str
        Where ``data`` came from: its stem is the design's name when ``data``
        has no ``name`` key, and it labels type errors.
    base : pathlib.Path, optional
        The directory a relative ``[plant] file`` is resolved against: the
        design file's (:func:`read_design`); without it, the working directory.

    Returns
    -------
    Design

    Raises
    ------
    flatdesign.errors.DesignFileError
        An unknown or missing key, a wrong type or a non-physical value,
        named by its key path (e.g. ``reference.radius``).

    Examples
    --------
    >>> import tomllib
    >>> data = tomllib.loads(builtin_design_text("default"))
    >>> design_from_dict(data).controller.sample_time
    0.01
    >>> design_from_dict({"robot": {}}).name  # doctest: +IGNORE_EXCEPTION_DETAIL
    Traceback (most recent call last):
    flatdesign.errors.DesignFileError: robot.wheel_radius: missing key
    """
    if not isinstance(data, dict):
        raise DesignFileError(f"design: expected a TOML table, got {describe(data)}")
    try:
        legacy = {name for model in map(registry.get, registry.names(installed=False))
                  for name in model.extras.legacy_tables or {}}
        _check_keys(data, _TOP | legacy, "")
        plant = _plant(data, base)
        model = plant.model
        D = derive_model(model)
        order, m = D.relative_degrees[0], len(model.plant.flat_output)
        reference = reference_from_table(_table(data, "reference"))
        controller = _controller(data, order)
        initial = InitialState(model, dict(_table(data, "initial")))
        dist_t = dict(_table(data, "disturbance", required=False) or {"type": "none"})
        kind = dist_t.pop("type", "none")
        if kind not in DISTURBANCE_TYPES:
            raise DesignFileError(f"disturbance.type: expected one of {DISTURBANCE_TYPES}, got {describe(kind)}")
        _check_keys(dist_t, _DISTURBANCE_KEYS[kind], "disturbance")
        disturbance = Disturbance(type=kind, channels=m, **dist_t)
        noise_t = _table(data, "measurement_noise", required=False)
        _check_keys(noise_t, {"std", "seed"}, "measurement_noise")
        noise = MeasurementNoise(states=len(model.plant.state), **noise_t)
        sweep_t = _table(data, "sweep", required=False)
        _check_keys(sweep_t, set(SPREADS), "sweep")
        spreads = SweepSpreads(**sweep_t)
        name = data.get("name", Path(source).stem)
        description = data.get("description", "")
        if "duration" not in data:
            raise DesignFileError("duration: missing key")
        return Design(plant, reference, controller, initial, data["duration"], disturbance, noise, name, description,
                      spreads)
    except DesignFileError:
        raise
    except FlatdesignError as exc:  # a dataclass validator; its message names the key
        raise DesignFileError(str(exc)) from None
    except TypeError as exc:  # e.g. an unexpected keyword slipped through
        raise DesignFileError(f"design {source}: {exc}") from None


@dataclass(frozen=True, eq=False)
class LoadedDesign:
    """A design and the file it was loaded from (:class:`~flatdesign.simulation.design_file.DesignSource`)."""

    design: Design
    source: DesignSource


def read_design(name_or_path) -> LoadedDesign:
    """Load a design as :func:`load_design` does, keeping the bytes it parsed.

    Parameters
    ----------
    name_or_path : str or pathlib.Path
        A built-in name (:data:`BUILTIN_DESIGNS`) or a TOML file's path; a
        file of a built-in's name takes precedence.

    Returns
    -------
    LoadedDesign
        The design and its :class:`~flatdesign.simulation.design_file.DesignSource`
        (``source.data``: the bytes parsed, the ones to record or hash).

    Raises
    ------
    flatdesign.errors.DesignFileError
        As :func:`load_design`.

    Examples
    --------
    >>> loaded = read_design("default")
    >>> loaded.design.name, loaded.source.described_as
    ('default', 'built-in design file flatdesign/designs/default.toml')
    """
    src = read_design_source(name_or_path)
    data = files.parse_toml(src.text, f"design {src.source}", DesignFileError)
    base = None if src.path is None else Path(src.path).resolve().parent
    return LoadedDesign(design_from_dict(data, src.source, base), src)


def load_design(name_or_path) -> Design:
    """Load a design from a TOML file path or a built-in name (:data:`BUILTIN_DESIGNS`).

    A file is read by :func:`~flatdesign.simulation.design_file.read_design_source`:
    a regular file of at most :data:`flatdesign.files.DESIGN_FILE_MAX_BYTES`
    (1 MiB) of UTF-8, optionally with a byte-order mark; a FIFO, a device or
    a directory is refused as what it is. Tables and arrays may nest at most
    :data:`flatdesign.files.MAX_NESTING` deep (:func:`flatdesign.files.parse_toml`).

    Parameters
    ----------
    name_or_path : str, pathlib.Path or Design
        A built-in name (:data:`BUILTIN_DESIGNS`) or a TOML file's path; a
        file of a built-in's name takes precedence. A :class:`Design` is
        returned as it is.

    Returns
    -------
    Design

    Raises
    ------
    flatdesign.errors.DesignFileError
        No such file or name (with the closest built-in name), a file that is
        not a regular UTF-8 file within the size limit, or any invalid key,
        named by its key path.

    Examples
    --------
    >>> load_design("paper").name
    'paper'
    >>> load_design("defualt")  # doctest: +IGNORE_EXCEPTION_DETAIL
    Traceback (most recent call last):
    flatdesign.errors.DesignFileError: design: ... got 'defualt' (no such file); did you mean 'default'?
    """
    if isinstance(name_or_path, Design):
        return name_or_path
    return read_design(name_or_path).design
