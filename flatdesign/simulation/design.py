"""Simulation designs: robot, reference, outer loop, initial state, disturbances.

A design is a tree of frozen dataclasses, each validated in ``__post_init__``
(a bad value raises :class:`~flatdesign.errors.ParameterError` naming its key
path, e.g. ``reference.radius``), so ``dataclasses.replace`` on any node gives
a valid design or a clear error. Designs are written as TOML::

    name = "example"
    duration = 300.0                    # s
    [robot]
    wheel_radius = 0.033                # m
    track_width = 0.160                 # m
    wheel_speed_max = 6.67              # rad/s
    [reference]
    type = "circle"                     # circle | lemniscate | line
    radius = 1.5                        # m; also center, speed, direction, phase
    [controller]
    type = "pd"                         # pd (kp, kd) | pid (kp, ki, kd) | tf (expr) | polynomial (num, den)
    kp = 2.0
    kd = 3.0
    sample_time = 0.01                  # s
    discretization = "zoh"              # zoh | tustin
    [initial]
    pose = [1.7, -0.2, 1.5707963]       # m, m, rad
    speed = 0.1                         # m/s, negative = reverse
    [disturbance]                       # optional: none | constant | step | gaussian
    [measurement_noise]                 # optional: std = [m, m, rad], seed

:func:`load_design` reads a file path or a built-in name (``default``,
``paper``); unknown keys, missing gains of the chosen controller type, wrong
types and non-physical values raise :class:`~flatdesign.errors.DesignFileError`
naming the key. The loader also rejects an outer loop whose *sampled* error
dynamics are unstable at its ``sample_time`` (spectral radius of
:func:`flatdesign.control.outer_loop.sampled_error_matrix` >= 1), naming
``controller.sample_time``. A run is capped at :data:`MAX_SAMPLES` samples.

Examples
--------
>>> d = load_design("default")
>>> d.robot.wheel_radius, d.controller.sample_time
(0.033, 0.01)
>>> import dataclasses
>>> d2 = dataclasses.replace(d, initial=dataclasses.replace(d.initial, speed=0.0))
>>> d2.initial.speed
0.0
"""

from __future__ import annotations

import math
import os
import stat
from dataclasses import dataclass, field
from functools import cached_property
from importlib import resources
from pathlib import Path

import numpy as np

from flatdesign.errors import DesignFileError, FlatdesignError, ParameterError, ParameterTypeError, describe
from flatdesign.simulation.references import Circle, Lemniscate, Line, Reference, _finite

__all__ = ["Robot", "OuterLoopSpec", "InitialState", "Disturbance", "MeasurementNoise", "Design",
           "load_design", "design_from_dict", "BUILTIN_DESIGNS"]

BUILTIN_DESIGNS = ("default", "paper")
CONTROLLER_TYPES = ("pd", "pid", "tf", "polynomial")
DISTURBANCE_TYPES = ("none", "constant", "step", "gaussian")
MAX_SAMPLES = 10**7  # samples per run: 300 s at 100 Hz is 3e4; 1e7 float arrays stay well under 1 GB


def _vector(name, value, n, unit, nonnegative=False):
    if isinstance(value, (str, bytes)) or not hasattr(value, "__len__") or len(value) != n:
        raise ParameterTypeError(f"{name}: expected a list of {n} numbers in {unit}, got {describe(value)}")
    return tuple(_finite(f"{name}[{i}]", v, unit, nonnegative=nonnegative) for i, v in enumerate(value))


def _seed(name, value):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        raise ParameterTypeError(f"{name}: expected a non-negative integer, got {describe(value)}")
    return int(value)


@dataclass(frozen=True)
class Robot:
    """Model-B parameters: wheel radius ``r`` (m), track width ``d`` (m), wheel-speed limit (rad/s)."""

    wheel_radius: float
    track_width: float
    wheel_speed_max: float

    def __post_init__(self):
        for key, unit in (("wheel_radius", "m"), ("track_width", "m"), ("wheel_speed_max", "rad/s")):
            object.__setattr__(self, key, _finite(f"robot.{key}", getattr(self, key), unit, positive=True))

    @property
    def params(self):
        """``[r, d]`` as the CasADi functions take them."""
        return [self.wheel_radius, self.track_width]


@dataclass(frozen=True)
class OuterLoopSpec:
    """Outer loop ``G`` (per axis, ``a = p_d'' + G[p - p_d]``) and its sampling.

    ``type`` selects the parameters used: ``pd`` -> ``G = -(kp + kd s)``;
    ``pid`` -> ``G = -(kp + ki/s + kd s)``; ``tf`` -> ``expr`` parsed by
    :func:`flatdesign.control.tf_expression.parse_transfer_function`;
    ``polynomial`` -> ``num``/``den`` (highest power first).
    ``direction`` (+1/-1) is the zero-speed guard's sign; ``None`` takes the
    sign of the initial speed.
    """

    type: str = "pd"
    kp: float = 0.0
    kd: float = 0.0
    ki: float = 0.0
    expr: str = ""
    num: tuple = ()
    den: tuple = ()
    sample_time: float = 0.01
    discretization: str = "zoh"
    u_min: float = 0.02
    direction: int | None = None

    def __post_init__(self):
        if self.type not in CONTROLLER_TYPES:
            raise ParameterError(f"controller.type: expected one of {CONTROLLER_TYPES}, got {self.type!r}")
        for key in ("kp", "kd", "ki"):
            object.__setattr__(self, key, _finite(f"controller.{key}", getattr(self, key)))
        for key in ("num", "den"):
            vals = getattr(self, key)
            if isinstance(vals, (str, bytes)) or not hasattr(vals, "__len__"):
                raise ParameterTypeError(f"controller.{key}: expected a list of numbers, got {describe(vals)}")
            object.__setattr__(self, key, tuple(_finite(f"controller.{key}[{i}]", v) for i, v in enumerate(vals)))
        if not isinstance(self.expr, str):
            raise ParameterTypeError(f"controller.expr: expected a string, got {describe(self.expr)}")
        object.__setattr__(self, "sample_time", _finite("controller.sample_time", self.sample_time, "s", positive=True))
        object.__setattr__(self, "u_min", _finite("controller.u_min", self.u_min, "m/s", positive=True))
        if self.discretization not in ("zoh", "tustin"):
            raise ParameterError(f"controller.discretization: expected 'zoh' or 'tustin', got {self.discretization!r}")
        if self.direction not in (None, 1, -1) or isinstance(self.direction, bool):
            raise ParameterError(f"controller.direction: expected 1 or -1, got {self.direction!r}")
        try:
            self.transfer_function  # build once: a bad G fails here, naming the key
        except FlatdesignError as exc:
            raise ParameterError(f"controller: invalid outer loop: {exc}") from None

    @cached_property
    def transfer_function(self):
        """``G`` as a :class:`control.TransferFunction`."""
        from flatdesign.control import outer_loop, tf_expression
        if self.type == "pd":
            return outer_loop.pd_loop(self.kp, self.kd)
        if self.type == "pid":
            return outer_loop.pid_loop(self.kp, self.ki, self.kd)
        if self.type == "tf":
            if not self.expr:
                raise ParameterError("controller.expr: expected a transfer function in s, got ''")
            return tf_expression.parse_transfer_function(self.expr)
        if not self.num or not self.den:
            raise ParameterError("controller.num/den: expected two non-empty coefficient lists")
        return outer_loop.make_outer_loop(list(self.num), list(self.den))

    @cached_property
    def discrete(self):
        """The :class:`~flatdesign.control.outer_loop.DiscreteOuterLoop` the controller runs."""
        from flatdesign.control import outer_loop
        return outer_loop.discretize(self.transfer_function, self.sample_time, self.discretization)

    @cached_property
    def sampled_stability(self):
        """``(spectral_radius, stable)`` of the sampled error dynamics at ``sample_time``.

        See :func:`flatdesign.control.outer_loop.sampled_error_stability`.
        """
        from flatdesign.control import outer_loop
        return outer_loop.sampled_error_stability(self.transfer_function, self.sample_time, self.discretization)

    @cached_property
    def certificate(self):
        """Criteria 1 and 2 for ``G`` (:func:`flatdesign.control.certification.certify`)."""
        from flatdesign.control import certification
        return certification.certify(self.transfer_function)


@dataclass(frozen=True)
class InitialState:
    """Initial pose ``(x, y, theta)`` (m, m, rad) and controller speed ``u(0)`` (m/s)."""

    pose: tuple
    speed: float = 0.0

    def __post_init__(self):
        x, y, th = _vector("initial.pose", self.pose, 3, "m, m, rad")
        object.__setattr__(self, "pose", (x, y, th))
        object.__setattr__(self, "speed", _finite("initial.speed", self.speed, "m/s"))


@dataclass(frozen=True)
class Disturbance:
    """Disturbance ``n(t)`` added to the acceleration command (Fig. 12), m/s^2 per axis.

    ``none``; ``constant`` (``value``); ``step`` (``value`` from ``time`` on);
    ``gaussian``: independent samples with standard deviation ``std`` held
    over each sample period, optionally low-pass filtered (2nd-order
    Butterworth, ``bandwidth_hz``) and rescaled to keep ``std``; ``seed``.
    """

    type: str = "none"
    value: tuple = (0.0, 0.0)
    time: float = 0.0
    std: tuple = (0.0, 0.0)
    seed: int = 0
    bandwidth_hz: float | None = None

    def __post_init__(self):
        if self.type not in DISTURBANCE_TYPES:
            raise ParameterError(f"disturbance.type: expected one of {DISTURBANCE_TYPES}, got {self.type!r}")
        object.__setattr__(self, "value", _vector("disturbance.value", self.value, 2, "m/s^2"))
        std = (self.std, self.std) if isinstance(self.std, (int, float)) and not isinstance(self.std, bool) else self.std
        object.__setattr__(self, "std", _vector("disturbance.std", std, 2, "m/s^2", nonnegative=True))
        object.__setattr__(self, "time", _finite("disturbance.time", self.time, "s", nonnegative=True))
        object.__setattr__(self, "seed", _seed("disturbance.seed", self.seed))
        if self.bandwidth_hz is not None:
            object.__setattr__(self, "bandwidth_hz",
                               _finite("disturbance.bandwidth_hz", self.bandwidth_hz, "Hz", positive=True))

    def samples(self, t, Ts):
        """Disturbance at sample times ``t`` (held over each period), shape ``(N, 2)``."""
        t = np.asarray(t, dtype=float)
        if self.type == "none":
            return np.zeros((t.size, 2))
        if self.type == "constant":
            return np.tile(self.value, (t.size, 1))
        if self.type == "step":
            return np.outer(t >= self.time, self.value).astype(float)
        rng = np.random.default_rng(self.seed)
        white = rng.standard_normal((t.size, 2))
        if self.bandwidth_hz is not None and self.bandwidth_hz < 0.5 / Ts:
            from scipy import signal
            sos = signal.butter(2, self.bandwidth_hz, fs=1.0 / Ts, output="sos")
            impulse = signal.sosfilt(sos, np.r_[1.0, np.zeros(4095)])
            # rescale so the stationary standard deviation stays `std`
            white = signal.sosfilt(sos, white, axis=0) / math.sqrt(float(np.sum(impulse**2)))
        return white * np.asarray(self.std)


@dataclass(frozen=True)
class MeasurementNoise:
    """Gaussian noise added to the measured pose: ``std = (m, m, rad)``, ``seed``."""

    std: tuple = (0.0, 0.0, 0.0)
    seed: int = 1

    def __post_init__(self):
        object.__setattr__(self, "std", _vector("measurement_noise.std", self.std, 3, "m, m, rad", nonnegative=True))
        object.__setattr__(self, "seed", _seed("measurement_noise.seed", self.seed))

    def samples(self, n):
        if not any(self.std):
            return np.zeros((n, 3))
        return np.random.default_rng(self.seed).standard_normal((n, 3)) * np.asarray(self.std)


@dataclass(frozen=True)
class Design:
    """One closed-loop scenario; see the module docstring for the TOML layout."""

    robot: Robot
    reference: Reference
    controller: OuterLoopSpec
    initial: InitialState
    duration: float = 300.0
    disturbance: Disturbance = field(default_factory=Disturbance)
    noise: MeasurementNoise = field(default_factory=MeasurementNoise)
    name: str = "custom"
    description: str = ""

    def __post_init__(self):
        for key, cls in (("robot", Robot), ("reference", Reference), ("controller", OuterLoopSpec),
                         ("initial", InitialState), ("disturbance", Disturbance), ("noise", MeasurementNoise)):
            if not isinstance(getattr(self, key), cls):
                raise ParameterTypeError(f"{key}: expected a {cls.__name__}, got {describe(getattr(self, key))}")
        object.__setattr__(self, "duration", _finite("duration", self.duration, "s", positive=True))
        if self.duration < self.controller.sample_time:
            raise ParameterError(f"duration: expected at least one sample time ({self.controller.sample_time} s), "
                                 f"got {self.duration}")
        samples = self.duration / self.controller.sample_time
        if not samples < MAX_SAMPLES - 0.5:  # n_samples = round(samples) + 1 <= MAX_SAMPLES
            raise ParameterError(f"duration: expected at most {MAX_SAMPLES} samples "
                                 f"(duration <= {(MAX_SAMPLES - 1) * self.controller.sample_time:g} s "
                                 f"at sample_time = {self.controller.sample_time} s), got {self.duration} s "
                                 f"({samples:.3g} samples)")

    @property
    def direction(self) -> int:
        """Driving direction: the controller's ``direction`` or the sign of the initial speed."""
        if self.controller.direction is not None:
            return self.controller.direction
        return -1 if self.initial.speed < 0 else 1

    @property
    def n_samples(self) -> int:
        return int(round(self.duration / self.controller.sample_time)) + 1

    def sample_times(self) -> np.ndarray:
        return np.arange(self.n_samples) * self.controller.sample_time

    def controller_config(self):
        """:class:`~flatdesign.control.controller.ControllerConfig` of this design."""
        from flatdesign.control.controller import ControllerConfig
        return ControllerConfig(self.robot.wheel_radius, self.robot.track_width, self.robot.wheel_speed_max,
                                self.controller.discrete, u_min=self.controller.u_min, direction=self.direction)


# --------------------------------------------------------------------------- TOML loading

_TOP = {"name", "description", "duration", "robot", "reference", "controller", "initial",
        "disturbance", "measurement_noise"}
_REFERENCE_KEYS = {"circle": {"radius", "center", "speed", "direction", "phase"},
                   "lemniscate": {"size", "period", "center", "phase"},
                   "line": {"start", "heading", "speed"}}
_CONTROLLER_COMMON = {"type", "sample_time", "discretization", "u_min", "direction"}
_CONTROLLER_GAINS = {"pd": ("kp", "kd"), "pid": ("kp", "ki", "kd"), "tf": ("expr",), "polynomial": ("num", "den")}
_CONTROLLER_KEYS = {kind: set(keys) for kind, keys in _CONTROLLER_GAINS.items()}  # all required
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
            raise DesignFileError(f"{where}.{key}: unknown key (allowed: {', '.join(sorted(allowed))})"
                                  if where else f"{key}: unknown key (allowed: {', '.join(sorted(allowed))})")


def _typed(table, where, types):
    kind = table.get("type", next(iter(types)))
    if kind not in types:
        raise DesignFileError(f"{where}.type: expected one of {tuple(types)}, got {describe(kind)}")
    _check_keys(table, types[kind] | {"type"} | (_CONTROLLER_COMMON if where == "controller" else set()), where)
    return kind, {k: v for k, v in table.items() if k != "type"}


def design_from_dict(data: dict, source: str = "<dict>") -> Design:
    """Build a :class:`Design` from parsed TOML; errors are :class:`DesignFileError`.

    Examples
    --------
    >>> design_from_dict({"robot": {}}).name  # doctest: +IGNORE_EXCEPTION_DETAIL
    Traceback (most recent call last):
    flatdesign.errors.DesignFileError: robot.wheel_radius: missing key
    """
    if not isinstance(data, dict):
        raise DesignFileError(f"design: expected a TOML table, got {describe(data)}")
    try:
        _check_keys(data, _TOP, "")
        robot_t = _table(data, "robot")
        _check_keys(robot_t, {"wheel_radius", "track_width", "wheel_speed_max"}, "robot")
        for key in ("wheel_radius", "track_width", "wheel_speed_max"):
            if key not in robot_t:
                raise DesignFileError(f"robot.{key}: missing key")
        robot = Robot(**robot_t)
        kind, ref_t = _typed(_table(data, "reference"), "reference", _REFERENCE_KEYS)
        reference = {"circle": Circle, "lemniscate": Lemniscate, "line": Line}[kind](**ref_t)
        kind, ctl_t = _typed(_table(data, "controller"), "controller", _CONTROLLER_KEYS)
        for key in _CONTROLLER_GAINS[kind]:
            if key not in ctl_t:  # a missing gain must not silently become 0
                raise DesignFileError(f"controller.{key}: missing key (type {kind!r} needs "
                                      f"{', '.join(_CONTROLLER_GAINS[kind])})")
        controller = OuterLoopSpec(type=kind, **ctl_t)
        rho, stable = controller.sampled_stability
        if not stable:
            raise DesignFileError(f"controller.sample_time: the sampled error dynamics are unstable at "
                                  f"{controller.sample_time} s ({controller.discretization}): spectral radius "
                                  f"{rho:.6g} >= 1; reduce the sample time or the gains")
        init_t = _table(data, "initial")
        _check_keys(init_t, {"pose", "speed"}, "initial")
        if "pose" not in init_t:
            raise DesignFileError("initial.pose: missing key")
        initial = InitialState(**init_t)
        kind, dist_t = _typed(_table(data, "disturbance", required=False) or {"type": "none"}, "disturbance",
                              _DISTURBANCE_KEYS)
        disturbance = Disturbance(type=kind, **dist_t)
        noise_t = _table(data, "measurement_noise", required=False)
        _check_keys(noise_t, {"std", "seed"}, "measurement_noise")
        noise = MeasurementNoise(**noise_t)
        name = data.get("name", Path(source).stem)
        description = data.get("description", "")
        for key, value in (("name", name), ("description", description)):
            if not isinstance(value, str):
                raise DesignFileError(f"{key}: expected a string, got {describe(value)}")
        if "duration" not in data:
            raise DesignFileError("duration: missing key")
        return Design(robot, reference, controller, initial, data["duration"], disturbance, noise, name, description)
    except DesignFileError:
        raise
    except FlatdesignError as exc:  # a dataclass validator; its message names the key
        raise DesignFileError(str(exc)) from None
    except TypeError as exc:  # e.g. an unexpected keyword slipped through
        raise DesignFileError(f"design {source}: {exc}") from None


def load_design(name_or_path) -> Design:
    """Load a design from a TOML file path or a built-in name (``default``, ``paper``).

    A file is read by :func:`flatdesign.files.read_text`: a regular file of
    at most :data:`flatdesign.files.DESIGN_FILE_MAX_BYTES` (1 MiB) of UTF-8,
    optionally with a byte-order mark; a FIFO, a device or a directory is
    refused as what it is. Tables and arrays may nest at most
    :data:`flatdesign.files.MAX_NESTING` deep (:func:`flatdesign.files.parse_toml`).

    Examples
    --------
    >>> load_design("paper").name
    'paper'
    """
    from flatdesign import files
    if isinstance(name_or_path, Design):
        return name_or_path
    if not isinstance(name_or_path, (str, Path)):
        raise DesignFileError(f"design: expected a file path or a built-in name, got {describe(name_or_path)}")
    name = str(name_or_path)
    if name == "":
        raise DesignFileError(f"design: expected a TOML file path or one of {BUILTIN_DESIGNS}, got an empty string")
    if name in BUILTIN_DESIGNS and not _is_regular_file(name):  # a file of that name takes precedence
        text = resources.files("flatdesign").joinpath("designs", f"{name}.toml").read_text(encoding="utf-8")
        source = f"{name}.toml"
    elif _missing(name):
        raise DesignFileError(f"design: expected a TOML file path or one of {BUILTIN_DESIGNS}, "
                              f"got {name!r} (no such file)")
    else:
        text = files.read_text(name, "design", files.DESIGN_FILE_MAX_BYTES, DesignFileError)
        source = name
    data = files.parse_toml(text, f"design {source}", DesignFileError)
    return design_from_dict(data, source)


def _is_regular_file(path: str) -> bool:
    try:
        return stat.S_ISREG(os.stat(path).st_mode)
    except (OSError, ValueError):
        return False


def _missing(path: str) -> bool:
    """True if nothing exists at ``path`` (other failures, e.g. a name too long, are read_text's to report)."""
    try:
        os.stat(path)
    except (FileNotFoundError, NotADirectoryError):
        return True
    except (OSError, ValueError):
        return False
    return False
