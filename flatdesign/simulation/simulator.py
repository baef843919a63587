"""Closed-loop simulation of the sampled two-loop controller on any plant driven by its actuators.

Two modes:

* :func:`simulate` -- the real thing: a sampled controller (default
  :class:`~flatdesign.control.controller.SampledController` of the design, or
  any object with ``reset(prolongation)`` and ``step(plant_state, ref,
  disturbance) -> (actuators, flags)``, e.g. the compiled C controller)
  drives the plant's actuated dynamics (the article's model B). The actuator
  commands are held over each sample (ZOH) and the plant is stepped by its
  exact held-input flow when it declares one
  (:attr:`flatdesign.control.inner_loop.InnerLoop.held_flow`: exact under
  the hold), else by a fixed-step RK4 (``substeps`` per sample) built in
  CasADi from :attr:`flatdesign.control.inner_loop.InnerLoop.actuated_dynamics`
  (:func:`plant_step_function`). The
  plant may use other parameters than the controller (model mismatch).
  Measurement noise is added to the state the controller sees; the
  disturbance goes to its disturbance input (added to the command, Fig. 12).
  For a controller whose step is a CasADi function the whole horizon runs as
  one CasADi ``mapaccum`` of (controller step + plant step): the same arithmetic as
  the object path, only without a Python loop.
* :func:`simulate_continuous` -- the ideal continuous-time loop: ``rho``, the
  outer loop (``G_p`` realized with :func:`control.ss`, plus the derivative
  gains on the measured error derivatives) and the plant integrated together
  by ``solve_ivp`` with tight tolerances, no sampling and no saturation (it
  is only flagged). Its flat-output error is the linear prediction of
  eq. 43, ``e^(r) = G e + n``.

Examples
--------
>>> from flatdesign.simulation.design import load_design
>>> import dataclasses
>>> d = dataclasses.replace(load_design("default"), duration=2.0)
>>> res = simulate(d)
>>> res.state.shape, res.actuators.shape
((201, 3), (201, 2))
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from flatdesign.control.actuator_ranges import ActuatorRanges
from flatdesign.control.controller import SampledController, outer_loop_command, step_function_outputs
from flatdesign.control.inner_loop import inner_loop
from flatdesign.errors import ParameterError, ParameterTypeError, describe
from flatdesign.memo import Memo
from flatdesign.simulation.design import load_design
from flatdesign.validation import check_int, check_real, check_substeps

__all__ = ["SimulationResult", "CasadiStepController", "simulate", "simulate_continuous", "plant_step_function",
           "plant_integrator", "DEFAULT_SUBSTEPS"]


@dataclass(frozen=True, eq=False)
class SimulationResult:
    """Sampled signals of one run; row ``k`` is time ``t[k]``.

    Attributes
    ----------
    t : (N,) s
    state : (N, n_x) true plant state at ``t[k]`` (e.g. a position and a heading ``x, y, theta``)
    ref : (N, (r + 1) m) reference jet ``y_d, ..., y_d^(r)`` (derivative-major)
    actuators : (N, n_act) actuator commands applied on ``[t[k], t[k+1])``
    flags : (N, 2) bool ``[saturated, singular]`` reported by the controller
    command : (N, m) commanded ``v = y^(r)`` (NaN when the controller does not expose it)
    prolongation : (N, n_zeta) controller prolongation states before the step (NaN when not exposed)
    error : (N, m) flat-output error ``y - y_d``
    actuator_ranges : ActuatorRanges, the actuators' ranges (``actuator_limits``: the magnitude each stays within)
    rejected : (N,) bool, samples the controller rejected as bad input
    names : dict of the state, actuator, flat-output, prolongation and monitored-limit names
    monitored : (N, k) each monitored quantity (``FlatPlant.limits``) at the true state, the
        prolongation states and the applied actuators of sample ``k`` (``k = 0`` columns without any)
    monitored_ranges : ActuatorRanges or None, their ranges (None without monitored limits)
    """

    t: np.ndarray
    state: np.ndarray
    ref: np.ndarray
    actuators: np.ndarray
    flags: np.ndarray
    command: np.ndarray
    prolongation: np.ndarray
    error: np.ndarray
    actuator_ranges: ActuatorRanges
    rejected: np.ndarray
    names: dict
    monitored: np.ndarray | None = None
    monitored_ranges: ActuatorRanges | None = None

    @property
    def error_norm(self) -> np.ndarray:
        return np.linalg.norm(self.error, axis=1)

    @property
    def actuator_limits(self) -> np.ndarray:
        """``max(-low_i, high_i)``: ``|act_i|`` never exceeds it (the limit itself where the range is symmetric)."""
        return np.maximum(-self.actuator_ranges.low_array, self.actuator_ranges.high_array)


_PLANT_STEPS = Memo("plant step")


#: RK4 steps per sample for a plant without a closed-form held-input flow.
DEFAULT_SUBSTEPS = 4


def _plant_stepping(model, substeps):
    """``(held_flow, None)`` for the exact flow, or ``(None, n)`` for ``n`` RK4 substeps: the one rule."""
    flow = inner_loop(model).held_flow if substeps is None else None
    return (flow, None) if flow is not None else (None, DEFAULT_SUBSTEPS if substeps is None else substeps)


def plant_integrator(model, substeps=None) -> str:
    """How :func:`plant_step_function` steps ``model``'s plant: ``"exact flow"`` or ``"RK4, N substeps"``."""
    flow, n = _plant_stepping(model, check_substeps(substeps))
    return "exact flow" if flow is not None else f"RK4, {n} substeps"


def plant_step_function(model, sample_time: float | None, substeps: int | None = None) -> ca.Function:
    """``fd_plant_step(x, act, params) -> x_next``: one sample of the actuated plant, actuators held.

    With ``substeps=None`` (the default) the plant's exact held-input flow
    (:attr:`flatdesign.symbolic.plant.FlatPlant.held_flow`, proved by
    :func:`flatdesign.symbolic.proofs.held_input_flow`) when it declares one,
    otherwise :data:`DEFAULT_SUBSTEPS` RK4 steps; with an integer, that many
    RK4 steps of length ``sample_time / substeps`` in any case. With
    ``sample_time=None`` the same integrator is returned with the step length
    as an input instead (for a free final time, e.g.
    :mod:`flatdesign.simulation.min_time`): ``fd_plant_step_variable(x, act,
    params, period) -> x_next``, ``period`` being the whole held interval.
    Built once per live model, sample time and substeps.

    Parameters
    ----------
    model : flatdesign.symbolic.plant.PlantModel
    sample_time : float or None
        The held interval (s), or None for an input.
    substeps : int or None
        RK4 steps per interval, or None for the plant's exact flow when it has one.

    Returns
    -------
    casadi.Function

    Examples
    --------
    >>> from flatdesign import registry
    >>> f = plant_step_function(registry.get(registry.BUILTIN_PLANTS[0]), 0.01)  # its actuators in
    >>> [round(float(v), 6) + 0.0 for v in np.array(f([0, 0, 0], [10.0, 10.0], [0.033, 0.16, 6.67])).ravel()]
    [0.0033, 0.0, 0.0]
    """
    if sample_time is not None:
        sample_time = check_real("sample_time", sample_time, "s", positive=True)
    substeps = check_substeps(substeps)
    return _PLANT_STEPS.get(model, lambda: _plant_step(model, sample_time, substeps), extra=(sample_time, substeps))


def _plant_step(model, sample_time, substeps) -> ca.Function:
    """:func:`plant_step_function` built anew (its arguments checked)."""
    variable = sample_time is None
    loop = inner_loop(model)
    x = ca.SX.sym("x", len(loop.plant_states))
    act = ca.SX.sym("act", len(loop.actuators))
    params = ca.SX.sym("params", len(loop.parameters))
    period = ca.SX.sym("period") if variable else None
    interval = period if variable else sample_time
    flow, n = _plant_stepping(model, substeps)
    if flow is not None:
        (z,) = flow.call([x, act, params, interval])
    else:
        f = loop.actuated_dynamics
        h = interval / n
        z = x
        for _ in range(n):
            k1 = f(z, act, params)
            k2 = f(z + 0.5 * h * k1, act, params)
            k3 = f(z + 0.5 * h * k2, act, params)
            k4 = f(z + h * k3, act, params)
            z = z + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
    if variable:
        return ca.Function("fd_plant_step_variable", [x, act, params, period], [z],
                           ["x", "act", "params", "period"], ["x_next"])
    return ca.Function("fd_plant_step", [x, act, params], [z], ["x", "act", "params"], ["x_next"])


class CasadiStepController:
    """A controller given by a CasADi step ``(state, plant_state, ref, disturbance) -> (state_next, ...)``.

    The step's outputs are ``(state_next, actuators, flags, command, valid)``.

    Implements the simulator's object interface and lets :func:`simulate`
    run it with ``mapaccum``. ``state[0:n_prolongation]`` are its
    prolongation states (what ``reset`` sets). The step must have the five
    outputs of every flatdesign step function (see
    :mod:`flatdesign.control.controller`); on an invalid step (``valid`` 0)
    ``step`` returns zero actuators and flags, keeps the state and sets
    ``last_valid`` to False, like
    :class:`~flatdesign.control.controller.SampledController`.
    """

    def __init__(self, step_function: ca.Function, state_size: int, n_prolongation: int = 1):
        self.step_function = step_function_outputs(step_function)
        self.state_size = check_int("state_size", state_size, 0)
        self.n_prolongation = check_int("n_prolongation", n_prolongation, 0, self.state_size)
        self.state = np.zeros(self.state_size)
        self.last_command = np.full(step_function.size1_out(3), np.nan)
        self.last_valid = True

    def initial_state(self, prolongation=None):
        state = np.zeros(self.state_size)
        if prolongation is not None:
            state[:self.n_prolongation] = np.atleast_1d(np.asarray(prolongation, dtype=float))[:self.n_prolongation]
        return state

    def reset(self, prolongation=None):
        self.state = self.initial_state(prolongation)
        self.last_valid = True

    def step(self, plant_state, ref, disturbance=None):
        m = self.step_function.size1_in(3)
        disturbance = np.zeros(m) if disturbance is None else disturbance
        state_next, act, flags, command, valid = self.step_function(self.state, plant_state, ref, disturbance)
        self.last_command = np.array(command).reshape(-1)
        self.last_valid = float(valid) > 0.5
        if not self.last_valid:
            return np.zeros(self.step_function.size1_out(1)), np.zeros(2, dtype=bool)
        self.state = np.array(state_next).reshape(-1)
        return np.array(act).reshape(-1), np.array(flags).reshape(-1)[:2].astype(bool)


def _fast_parts(controller):
    """``(step_function, initial_state, n_prolongation)`` of a controller whose step is a CasADi function, else None.

    The default controller and :class:`CasadiStepController` (the baselines)
    qualify; any other object (e.g. the compiled C controller) runs through
    its ``step`` method in a loop.
    """
    if type(controller) is SampledController:
        cfg = controller.config
        return cfg.step_function, cfg.initial_state, cfg.n_prolongation
    if isinstance(controller, CasadiStepController):
        return controller.step_function, controller.initial_state, controller.n_prolongation
    return None


def _closed_loop_function(model, step, state_size, n_prolongation, sample_time, substeps):
    """One sample of (controller step + plant RK4) as a CasADi function for ``mapaccum``."""
    loop = inner_loop(model)
    n_x, m = len(loop.plant_states), loop.flat_dimension
    plant_step = plant_step_function(model, sample_time, substeps)
    z = ca.MX.sym("z", n_x + state_size)
    ref, dist = ca.MX.sym("ref", loop.reference_size), ca.MX.sym("disturbance", m)
    noise, params = ca.MX.sym("noise", n_x), ca.MX.sym("params", len(loop.parameters))
    x, state = z[0:n_x], z[n_x:]
    # On an invalid step the function itself gives state_next = state, actuators = flags = 0.
    state_next, act, flags, command, valid = step(state, x + noise, ref, dist)
    x_next = plant_step(x, act, params)
    out = ca.vertcat(act, flags[0:2], command, state[0:n_prolongation], 1 - valid)
    return ca.Function("fd_closed_loop", [z, ref, dist, noise, params], [ca.vertcat(x_next, state_next), out],
                       ["z", "ref", "disturbance", "noise", "params"], ["z_next", "out"])


def _plant_params(design, plant_params):
    """The plant's parameter vector: the design's, or ``plant_params`` (a dict of TOML keys or a full vector)."""
    loop = design.inner
    if plant_params is None:
        return design.plant.vector
    if isinstance(plant_params, dict):
        return design.plant.replace(**plant_params).vector
    arr = np.asarray(plant_params, dtype=float).reshape(-1)
    keys = design.model.parameter_keys
    if arr.shape == (len(design.plant.physical_keys),) and arr.size != len(keys):
        # the physical parameters only (e.g. (r, d)); limits are the design's
        return design.plant.replace(**dict(zip(design.plant.physical_keys, arr))).vector
    if arr.shape != (len(loop.parameters),) or not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise ParameterError(f"plant_params: expected positive values of {', '.join(keys)} (or of the physical "
                             f"{', '.join(design.plant.physical_keys)}), got {plant_params!r}")
    return arr


def _array(name, value, shape):
    arr = np.asarray(value, dtype=float)
    if arr.shape != shape or not np.all(np.isfinite(arr)):
        raise ParameterError(f"{name}: expected a finite array of shape {shape}, got shape {arr.shape}")
    return arr


def _inputs(design, t, disturbance, noise):
    loop = design.inner
    ref = design.reference_vector(t)
    dist = design.disturbance.samples(t, design.controller.sample_time) if disturbance is None \
        else _array("disturbance", disturbance, (t.size, loop.flat_dimension))
    meas = design.noise.samples(t.size) if noise is None else _array("noise", noise, (t.size, len(loop.plant_states)))
    return ref, dist, meas


def _names(loop):
    return {"state": loop.state_names, "actuators": loop.actuator_names, "flat_output": loop.flat_output_names,
            "prolongation": loop.prolongation_names, "monitored": loop.monitored_names}


def _monitored(loop, state, prolongation, act, plant_params, design_params) -> dict:
    """The ``monitored`` and ``monitored_ranges`` of a result: the values with the plant's parameters,
    the ranges with the design's (the limits the user stated)."""
    return {"monitored": loop.monitored_values(state, prolongation, act, plant_params),
            "monitored_ranges": loop.monitored_ranges(design_params)}


def simulate(design, controller=None, plant_params=None, *, substeps: int | None = None,
             disturbance=None, noise=None, initial_state=None, fast: bool = True
             ) -> SimulationResult:
    """Simulate ``design`` with a sampled controller on the plant driven by its actuators.

    Parameters
    ----------
    design : Design, str or Path
        A design, or a built-in name or TOML path (:func:`~flatdesign.simulation.design.load_design`).
    controller : object, optional
        ``reset(prolongation)`` and ``step(plant_state, ref, disturbance) ->
        (actuators, flags)``. Default: the design's
        :class:`~flatdesign.control.controller.SampledController` (fast path).
        If it has a ``state`` array, its first entries are reported as the
        prolongation states.
    plant_params : dict or sequence, optional
        The plant's parameters (model mismatch): a dict of TOML keys, the
        full vector, or the physical parameters only; default the design's.
    substeps : int or None
        None (default): the plant's exact held-input flow when it declares one, else
        4 RK4 steps per sample; an integer: that many RK4 steps per sample.
    disturbance : (N, m) array, optional
        Overrides the design's disturbance samples.
    noise : (N, n_x) array, optional
        Overrides the design's measurement-noise samples.
    initial_state : (n_x,) array, optional
        Overrides the design's initial plant state.
    fast : bool
        Run controllers whose step is a CasADi function as one ``mapaccum``;
        ``False`` forces the per-sample Python loop (same numbers).

    Returns
    -------
    SimulationResult
        Time, plant state, reference jet, actuator commands, flags, command,
        prolongation states and flat-output error at every sample of
        ``design.sample_times()``.

    Examples
    --------
    >>> import dataclasses
    >>> from flatdesign.simulation.design import load_design
    >>> design = dataclasses.replace(load_design("default"), duration=2.0)
    >>> result = simulate(design, plant_params={"wheel_radius": 0.0297})   # mismatch: 10 % below the design's value
    >>> result.t.shape, result.error.shape, bool(result.error_norm[-1] < result.error_norm[0])
    ((201,), (201, 2), True)
    """
    design = load_design(design)
    loop = design.inner
    t = design.sample_times()
    Ts = design.controller.sample_time
    params = _plant_params(design, plant_params)
    ref, dist, meas = _inputs(design, t, disturbance, noise)
    x0 = design.initial.plant_state() if initial_state is None \
        else _array("initial_state", initial_state, (len(loop.plant_states),))
    zeta0 = design.initial.prolongation()
    limits = loop.ranges(design.plant.vector)
    if controller is None:
        controller = SampledController(design.controller_config())
    parts = _fast_parts(controller) if fast else None
    m = loop.flat_dimension
    if parts is not None:
        step, initial, n_z = parts
        state0 = np.asarray(initial(zeta0 if n_z else None), dtype=float).reshape(-1)
        F = _closed_loop_function(design.model, step, state0.size, n_z, Ts, substeps)
        Z, OUT = _run_blocks(F, np.concatenate([x0, state0]), ref, dist, meas, params)
        n_x, n_a = len(x0), len(loop.actuators)
        state = np.vstack([x0, Z[0:n_x, :-1].T])
        k = 0
        act = OUT[k:k + n_a].T
        k += n_a
        flags = OUT[k:k + 2].T.astype(bool)
        k += 2
        command = OUT[k:k + m].T
        k += m
        prolongation = OUT[k:k + n_z].T
        k += n_z
        rejected = OUT[k].astype(bool)
        prolongation = np.pad(prolongation, ((0, 0), (0, len(loop.prolongation_states) - n_z)),
                              constant_values=np.nan)
    else:
        state, act, flags, command, prolongation, rejected = _simulate_loop(
            design, controller, t, ref, dist, meas, x0, zeta0, params, substeps)
    error = state[:, [loop.plant_states.index(c) for c in loop.flat_output]] - ref[:, :m]
    return SimulationResult(t, state, ref, act, flags, command, prolongation, error, limits, rejected, _names(loop),
                            **_monitored(loop, state, prolongation, act, params, design.plant.vector))


#: Samples per CasADi ``mapaccum`` call. The horizon runs block by block, the state carried
#: between blocks (the same arithmetic): CasADi keeps about 4 kB of work per sample of a call, so
#: one call over a long run would need gigabytes; per block it is ~40 MB.
BLOCK_SAMPLES = 10_000


def _run_blocks(F, z0, ref, dist, meas, params):
    """``F.mapaccum`` over the horizon in blocks of :data:`BLOCK_SAMPLES`: ``(Z, OUT)`` as one call gives."""
    n = ref.shape[0]
    Z = np.empty((F.size1_out(0), n))
    OUT = np.empty((F.size1_out(1), n))
    runs = {}
    z = z0
    for start in range(0, n, BLOCK_SAMPLES):
        stop = min(start + BLOCK_SAMPLES, n)
        size = stop - start
        run = runs.get(size)
        if run is None:
            run = runs[size] = F.mapaccum("fd_closed_loop_block", size)
        z_block, out = run(z, ref[start:stop].T, dist[start:stop].T, meas[start:stop].T,
                           np.tile(params[:, None], (1, size)))
        Z[:, start:stop], OUT[:, start:stop] = np.array(z_block), np.array(out)
        z = Z[:, stop - 1]
    return Z, OUT


def _simulate_loop(design, controller, t, ref, dist, meas, x0, zeta0, params, substeps):
    loop = design.inner
    for attr in ("reset", "step"):
        if not callable(getattr(controller, attr, None)):
            raise ParameterTypeError(f"controller: expected an object with reset() and step(), "
                                     f"got {describe(controller)}")
    plant_step = plant_step_function(design.model, design.controller.sample_time, substeps)
    n, n_x, n_a, m, n_z = t.size, len(x0), len(loop.actuators), loop.flat_dimension, len(zeta0)
    state = np.empty((n, n_x))
    act = np.empty((n, n_a))
    flags = np.zeros((n, 2), dtype=bool)
    command = np.full((n, m), np.nan)
    prolongation = np.full((n, n_z), np.nan)
    rejected = np.zeros(n, dtype=bool)
    controller.reset(zeta0 if n_z > 1 else (float(zeta0[0]) if n_z else None))
    x = x0
    has_state = hasattr(controller, "state")
    for k in range(n):
        state[k] = x
        if has_state and n_z:
            prolongation[k] = np.asarray(controller.state, dtype=float).reshape(-1)[:n_z]
        a, f = controller.step(x + meas[k], ref[k], dist[k])
        act[k] = np.asarray(a, dtype=float).reshape(n_a)
        flags[k] = np.asarray(f).reshape(-1)[:2].astype(bool)
        rejected[k] = not getattr(controller, "last_valid", True)
        for attr in ("last_command", "last_accel"):
            if hasattr(controller, attr):
                command[k] = getattr(controller, attr)
                break
        x = np.array(plant_step(x, act[k], params)).reshape(n_x)
    return state, act, flags, command, prolongation, rejected


# --------------------------------------------------------------------------- continuous-time ideal loop

@dataclass(frozen=True, eq=False)
class _ContinuousOuterLoop:
    """The continuous realization ``(A, B, C, D)`` of ``G_p`` under the names
    :func:`~flatdesign.control.controller.outer_loop_command` reads.

    That function evaluates ``v = y_d^(r) + C xi + D e + sum_j k_j e^(j) + n``
    and ``A xi + B e``; with the continuous matrices the first is the
    outer-loop law of the ideal loop and the second is ``xi'`` (instead of
    ``xi+``), so the law is written once, in :mod:`flatdesign.control.controller`.
    """

    Ad: np.ndarray
    Bd: np.ndarray
    Cd: np.ndarray
    Dd: np.ndarray
    k_derivatives: tuple


def _continuous_rhs(design):
    import control  # python-control (seconds): only an improper outer loop

    from flatdesign.control.outer_loop import split_improper  # imports python-control, as above
    loop = design.inner
    m, r = loop.flat_dimension, loop.order
    G_p, gains = split_improper(design.controller.transfer_function, order=r)
    real = control.ss(G_p)
    n = real.nstates
    outer = _ContinuousOuterLoop(np.asarray(real.A, dtype=float).reshape(n, n),
                                 np.asarray(real.B, dtype=float).reshape(n, 1),
                                 np.asarray(real.C, dtype=float).reshape(1, n),
                                 np.asarray(real.D, dtype=float).reshape(1, 1), tuple(float(g) for g in gains))
    n_x, n_z = len(loop.plant_states), len(loop.prolongation_states)
    X = ca.SX.sym("X", n_x + n_z + m * n)
    ref, dist = ca.SX.sym("ref", loop.reference_size), ca.SX.sym("disturbance", m)
    params = ca.SX.sym("params", len(loop.parameters))
    x, zeta = X[0:n_x], X[n_x:n_x + n_z]
    xi = [X[n_x + n_z + i * n: n_x + n_z + (i + 1) * n] for i in range(m)]
    e_jet = loop.flat_coordinates(x, zeta, params) - ref[0:m * r]
    command, xi_dot = outer_loop_command(outer, xi, e_jet, ref[m * r:], dist, m, r)
    w = loop.feedback(x, zeta, command, params)
    act = loop.actuator_commands(x, loop.plant_input_function(zeta, w), params)
    x_dot = loop.actuated_dynamics(x, act, params)
    X_dot = ca.vertcat(x_dot, loop.prolongation_rates(x, zeta, w), *xi_dot)
    return ca.Function("fd_continuous_loop", [X, ref, dist, params], [X_dot, act, command],
                       ["X", "ref", "disturbance", "params"], ["X_dot", "actuators", "command"]), n


def simulate_continuous(design, t_eval=None, disturbance=None, *, rtol: float = 1e-11,
                        atol: float = 1e-12) -> SimulationResult:
    """Ideal continuous-time two-loop controller on the plant (no sampling, no saturation).

    Parameters
    ----------
    design : Design
        Plant, reference, ``G``, initial state; the sample time is ignored
        except as the default output grid.
    t_eval : (N,) array, optional
        Output times; default ``design.sample_times()``.
    disturbance : callable, optional
        ``t -> n`` (``m`` values) added to the command; default none.
    rtol, atol : float
        :func:`scipy.integrate.solve_ivp` (DOP853) tolerances.

    Returns
    -------
    SimulationResult
        ``flags[:, 0]`` marks samples where the actuators *would* exceed
        their limits (nothing is clipped); ``flags[:, 1]`` marks the guarded
        quantity below its floor.

    Examples
    --------
    >>> from flatdesign.simulation.design import load_design
    >>> import dataclasses
    >>> d = dataclasses.replace(load_design("default"), duration=1.0)
    >>> simulate_continuous(d).error.shape
    (101, 2)
    """
    from scipy.integrate import solve_ivp  # SciPy: only the adaptive reference integration
    loop = design.inner
    m = loop.flat_dimension
    f, n = _continuous_rhs(design)
    params = design.plant.vector
    dist_fn = (lambda _t: np.zeros(m)) if disturbance is None else disturbance
    if not callable(dist_fn):
        raise ParameterTypeError(f"disturbance: expected a callable t -> n, got {describe(disturbance)}")
    t = design.sample_times() if t_eval is None else np.asarray(t_eval, dtype=float)
    x0, zeta0 = design.initial.plant_state(), design.initial.prolongation()
    n_x, n_z = x0.size, zeta0.size
    X0 = np.concatenate([x0, zeta0, np.zeros(m * n)])
    guard = loop.plant.guard
    floor = design.controller.guard_floor or (guard.floor if guard else None)
    values = dict(zip(loop.plant_states + loop.prolongation_states, X0))
    if guard is not None and abs(values[guard.quantity]) < floor:
        raise ParameterError(f"initial: the ideal continuous loop divides by {guard.quantity.name}; expected "
                             f"|{guard.quantity.name}| >= {floor:g} {guard.unit}, got {float(values[guard.quantity])!r}")

    def rhs(ti, X):
        return np.array(f(X, design.reference_vector([ti])[0], dist_fn(ti), params)[0]).reshape(-1)

    sol = solve_ivp(rhs, (t[0], t[-1]), X0, method="DOP853", t_eval=t, rtol=rtol, atol=atol)
    if not sol.success:
        raise ParameterError(f"design: the continuous simulation failed: {sol.message}")
    X = sol.y.T
    ref = design.reference_vector(t)
    dist = np.array([dist_fn(ti) for ti in t], dtype=float).reshape(t.size, m)
    _, A, C = f.map(t.size)(X.T, ref.T, dist.T, np.tile(params[:, None], (1, t.size)))
    act, command = np.array(A).T, np.array(C).T
    limits = loop.ranges(params)
    q_index = (loop.plant_states + loop.prolongation_states).index(guard.quantity) if guard else None
    singular = np.abs(X[:, q_index]) < floor if guard else np.zeros(t.size, dtype=bool)
    flags = np.column_stack([np.any((act > limits.high_array) | (act < limits.low_array), axis=1), singular])
    state = X[:, 0:n_x]
    error = state[:, [loop.plant_states.index(c) for c in loop.flat_output]] - ref[:, :m]
    return SimulationResult(t, state, ref, act, flags, command, X[:, n_x:n_x + n_z], error, limits,
                            np.zeros(t.size, dtype=bool), _names(loop),
                            **_monitored(loop, state, X[:, n_x:n_x + n_z], act, params, params))
