"""Closed-loop simulation of the sampled two-loop controller on model B.

Two modes:

* :func:`simulate` -- the real thing: a sampled controller (default
  :class:`~flatdesign.control.controller.SampledController` of the design, or any
  object with ``reset(initial_speed)`` and ``step(pose, ref, disturbance) ->
  (wheels, flags)``, e.g. the compiled C controller) drives model B. The
  wheel speeds are held over each sample (ZOH) and model B is integrated
  with a fixed-step RK4 (``substeps`` per sample) built in CasADi from
  :func:`flatdesign.control.inner_loop.model_b_function`. The plant may use other
  ``(r, d)`` than the controller (model mismatch). Measurement noise is added
  to the pose the controller sees; the disturbance goes to its disturbance
  input (added to ``a``, Fig. 12). For the default controller the whole
  horizon runs as one CasADi ``mapaccum`` of (controller step + RK4), which
  is the same arithmetic as the object path, only without a Python loop.
* :func:`simulate_continuous` -- the ideal continuous-time loop: ``rho``, the
  outer loop (``G_p`` realized with :func:`control.ss`, plus
  ``k_velocity * e'``) and model B integrated together by ``solve_ivp`` with
  tight tolerances, no sampling and no saturation (it is only flagged). Its
  position error is the linear prediction of eq. 43, ``e'' = G e + n``.

Examples
--------
>>> from flatdesign.simulation.design import load_design
>>> import dataclasses
>>> d = dataclasses.replace(load_design("default"), duration=2.0)
>>> res = simulate(d)
>>> res.pose.shape, res.wheels.shape
((201, 3), (201, 2))
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from flatdesign.control import inner_loop
from flatdesign.control.controller import SampledController, outer_loop_command, step_function_outputs
from flatdesign.errors import ParameterError, ParameterTypeError, describe

__all__ = ["SimulationResult", "CasadiStepController", "simulate", "simulate_continuous",
           "plant_step_function", "fit_pd_gains"]


@dataclass(frozen=True, eq=False)
class SimulationResult:
    """Sampled signals of one run; row ``k`` is time ``t[k]``.

    Attributes
    ----------
    t : (N,) s
    pose : (N, 3) true pose ``x, y, theta`` at ``t[k]``
    ref : (N, 6) ``p_d, p_d', p_d''``
    wheels : (N, 2) wheel speeds ``w_R, w_L`` applied on ``[t[k], t[k+1])`` (rad/s)
    flags : (N, 2) bool ``[saturated, singular]`` reported by the controller
    accel : (N, 2) commanded ``a`` (NaN when the controller does not expose it)
    u : (N,) controller speed state before the step (NaN when not exposed)
    error : (N, 2) ``p - p_d``
    wheel_speed_limit : float (rad/s)
    """

    t: np.ndarray
    pose: np.ndarray
    ref: np.ndarray
    wheels: np.ndarray
    flags: np.ndarray
    accel: np.ndarray
    u: np.ndarray
    error: np.ndarray
    wheel_speed_limit: float = np.inf

    @property
    def error_norm(self) -> np.ndarray:
        return np.hypot(self.error[:, 0], self.error[:, 1])


@lru_cache(maxsize=None)
def plant_step_function(sample_time: float | None, substeps: int = 4) -> ca.Function:
    """``fd_plant_rk4(pose, wheels, [r, d]) -> pose_next``: RK4 on model B, wheels held.

    ``substeps`` RK4 steps of length ``sample_time / substeps``. With
    ``sample_time=None`` the same integrator is returned with the step
    length as an input instead (for a free final time, e.g.
    :mod:`flatdesign.simulation.min_time`): ``fd_plant_rk4_variable(pose, wheels, [r, d],
    period) -> pose_next``, ``period`` being the whole held interval.

    Examples
    --------
    >>> f = plant_step_function(0.01)
    >>> [round(float(v), 6) + 0.0 for v in np.array(f([0, 0, 0], [10.0, 10.0], [0.033, 0.16])).ravel()]
    [0.0033, 0.0, 0.0]
    >>> g = plant_step_function(None)
    >>> g.name_in(), bool(np.array_equal(np.array(g([0, 0, 0.3], [10.0, 9.0], [0.033, 0.16], 0.01)),
    ...                                      np.array(f([0, 0, 0.3], [10.0, 9.0], [0.033, 0.16]))))
    (['pose', 'wheels', 'params', 'period'], True)
    """
    variable = sample_time is None
    if not variable and not (sample_time > 0 and np.isfinite(sample_time)):
        raise ParameterError(f"sample_time: expected a positive number in s, got {sample_time!r}")
    if isinstance(substeps, bool) or not isinstance(substeps, int) or substeps < 1:
        raise ParameterTypeError(f"substeps: expected a positive integer, got {describe(substeps)}")
    f = inner_loop.model_b_function()
    pose, wheels, params = ca.SX.sym("pose", 3), ca.SX.sym("wheels", 2), ca.SX.sym("params", 2)
    period = ca.SX.sym("period") if variable else None
    h = (period if variable else sample_time) / substeps
    x = pose
    for _ in range(substeps):
        k1 = f(x, wheels, params)
        k2 = f(x + 0.5 * h * k1, wheels, params)
        k3 = f(x + 0.5 * h * k2, wheels, params)
        k4 = f(x + h * k3, wheels, params)
        x = x + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
    if variable:
        return ca.Function("fd_plant_rk4_variable", [pose, wheels, params, period], [x],
                           ["pose", "wheels", "params", "period"], ["pose_next"])
    return ca.Function("fd_plant_rk4", [pose, wheels, params], [x], ["pose", "wheels", "params"], ["pose_next"])


def _fast_parts(controller):
    """``(step_function, initial_state)`` of a controller whose step is a CasADi function, else None.

    The default controller and the baselines qualify; any other object (e.g.
    the compiled C controller) runs through its ``step`` method in a loop.
    """
    if type(controller) is SampledController:
        return controller.config.step_function, controller.config.initial_state
    if isinstance(controller, CasadiStepController):
        return controller.step_function, controller.initial_state
    return None


class CasadiStepController:
    """A controller given by a CasADi step ``(state, pose, ref, disturbance) -> (state_next, wheels, flags, accel, valid)``.

    Implements the simulator's object interface and lets :func:`simulate`
    run it with ``mapaccum``. ``state[0]`` is the applied speed ``u``. The
    step must have the five outputs of every flatdesign step function (see
    :mod:`flatdesign.control.controller`); on an invalid step (``valid`` 0) ``step``
    returns zero wheels and flags, keeps the state and sets ``last_valid``
    to False, like :class:`~flatdesign.control.controller.SampledController`.
    """

    def __init__(self, step_function: ca.Function, state_size: int):
        self.step_function = step_function_outputs(step_function)
        self.state_size = int(state_size)
        self.state = np.zeros(self.state_size)
        self.last_accel = np.full(2, np.nan)
        self.last_valid = True

    def initial_state(self, initial_speed=0.0):
        state = np.zeros(self.state_size)
        state[0] = initial_speed
        return state

    def reset(self, initial_speed=0.0):
        self.state = self.initial_state(initial_speed)
        self.last_valid = True

    def step(self, pose, ref, disturbance=(0.0, 0.0)):
        state_next, wheels, flags, accel, valid = self.step_function(self.state, pose, ref, disturbance)
        self.last_accel = np.array(accel).reshape(-1)
        self.last_valid = float(valid) > 0.5
        if not self.last_valid:
            return np.zeros(2), np.zeros(2, dtype=bool)
        self.state = np.array(state_next).reshape(-1)
        return np.array(wheels).reshape(-1), np.array(flags).reshape(-1).astype(bool)


def _closed_loop_function(step, state_size, sample_time, substeps):
    """One sample of (controller step + plant RK4) as a CasADi function for ``mapaccum``."""
    rk4 = plant_step_function(sample_time, substeps)
    z = ca.MX.sym("z", 3 + state_size)
    ref, dist, noise, params = ca.MX.sym("ref", 6), ca.MX.sym("dist", 2), ca.MX.sym("noise", 3), ca.MX.sym("p", 2)
    pose, state = z[0:3], z[3:]
    # On an invalid step the function itself gives state_next = state, wheels = flags = 0.
    state_next, wheels, flags, accel, _valid = step(state, pose + noise, ref, dist)
    pose_next = rk4(pose, wheels, params)
    out = ca.vertcat(wheels, flags, accel, state[0])
    return ca.Function("fd_closed_loop", [z, ref, dist, noise, params], [ca.vertcat(pose_next, state_next), out],
                       ["z", "ref", "disturbance", "noise", "params"], ["z_next", "out"])


def _plant_params(design, plant_params):
    if plant_params is None:
        return np.array(design.robot.params, dtype=float)
    arr = np.asarray(plant_params, dtype=float).reshape(-1)
    if arr.shape != (2,) or not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise ParameterError(f"plant_params: expected [r, d], two positive lengths in m, got {plant_params!r}")
    return arr


def _inputs(design, t, disturbance, noise):
    ref = design.reference.evaluate(t)
    dist = design.disturbance.samples(t, design.controller.sample_time) if disturbance is None \
        else _array("disturbance", disturbance, (t.size, 2))
    meas = design.noise.samples(t.size) if noise is None else _array("noise", noise, (t.size, 3))
    return ref, dist, meas


def _array(name, value, shape):
    arr = np.asarray(value, dtype=float)
    if arr.shape != shape or not np.all(np.isfinite(arr)):
        raise ParameterError(f"{name}: expected a finite array of shape {shape}, got shape {arr.shape}")
    return arr


def simulate(design, controller=None, plant_params=None, *, substeps: int = 4,
             disturbance=None, noise=None, initial_pose=None, fast: bool = True) -> SimulationResult:
    """Simulate ``design`` with a sampled controller on model B.

    Parameters
    ----------
    design : Design
    controller : object, optional
        ``reset(initial_speed)`` and ``step(pose, ref, disturbance) ->
        (wheels, flags)``. Default: the design's
        :class:`~flatdesign.control.controller.SampledController` (fast path).
        If it has a ``state`` array, ``state[0]`` is reported as ``u``.
    plant_params : (r, d), optional
        Plant wheel radius and track width; default the design's (no mismatch).
    substeps : int
        RK4 steps per sample.
    disturbance : (N, 2) array, optional
        Overrides the design's disturbance samples (m/s^2).
    noise : (N, 3) array, optional
        Overrides the design's measurement-noise samples.
    initial_pose : (3,), optional
        Overrides ``design.initial.pose``.
    fast : bool
        Run controllers whose step is a CasADi function (the default one,
        :class:`CasadiStepController`) as one ``mapaccum``; ``False`` forces
        the per-sample Python loop over ``controller.step`` (same numbers).

    Returns
    -------
    SimulationResult
    """
    t = design.sample_times()
    Ts = design.controller.sample_time
    params = _plant_params(design, plant_params)
    ref, dist, meas = _inputs(design, t, disturbance, noise)
    pose0 = np.asarray(design.initial.pose if initial_pose is None else initial_pose, dtype=float).reshape(3)
    if controller is None:
        controller = SampledController(design.controller_config())
    parts = _fast_parts(controller) if fast else None
    if parts is not None:
        return _simulate_fast(design, *parts, t, ref, dist, meas, pose0, params, substeps)
    for attr in ("reset", "step"):
        if not callable(getattr(controller, attr, None)):
            raise ParameterTypeError(f"controller: expected an object with reset() and step(), "
                                     f"got {describe(controller)}")
    rk4 = plant_step_function(Ts, substeps)
    n = t.size
    pose = np.empty((n, 3))
    wheels = np.empty((n, 2))
    flags = np.zeros((n, 2), dtype=bool)
    accel = np.full((n, 2), np.nan)
    u = np.full(n, np.nan)
    controller.reset(design.initial.speed)
    x = pose0
    has_state = hasattr(controller, "state")
    for k in range(n):
        pose[k] = x
        if has_state:
            u[k] = float(np.asarray(controller.state).reshape(-1)[0])
        w, f = controller.step(x + meas[k], ref[k], dist[k])
        wheels[k] = np.asarray(w, dtype=float).reshape(2)
        flags[k] = np.asarray(f).reshape(-1)[:2].astype(bool)
        if hasattr(controller, "last_accel"):
            accel[k] = controller.last_accel
        x = np.array(rk4(x, wheels[k], params)).reshape(3)
    return SimulationResult(t, pose, ref, wheels, flags, accel, u, pose[:, :2] - ref[:, :2],
                            design.robot.wheel_speed_max)


def _simulate_fast(design, step, initial_state, t, ref, dist, meas, pose0, params, substeps):
    n = t.size
    state0 = np.asarray(initial_state(design.initial.speed), dtype=float).reshape(-1)
    F = _closed_loop_function(step, state0.size, design.controller.sample_time, substeps)
    run = F.mapaccum("fd_closed_loop_horizon", n)
    z0 = np.concatenate([pose0, state0])
    Z, OUT = run(z0, ref.T, dist.T, meas.T, np.tile(params[:, None], (1, n)))
    Z, OUT = np.array(Z), np.array(OUT)
    pose = np.vstack([pose0, Z[0:3, :-1].T])
    wheels, flags, accel, u = OUT[0:2].T, OUT[2:4].T.astype(bool), OUT[4:6].T, OUT[6]
    return SimulationResult(t, pose, ref, wheels, flags, accel, u, pose[:, :2] - ref[:, :2],
                            design.robot.wheel_speed_max)


# --------------------------------------------------------------------------- continuous-time ideal loop

@dataclass(frozen=True, eq=False)
class _ContinuousOuterLoop:
    """The continuous realization ``(A, B, C, D)`` of ``G_p`` under the names
    :func:`~flatdesign.control.controller.outer_loop_command` reads.

    That function evaluates ``a = p_d'' + C xi + D e + k_v e' + n`` and
    ``A xi + B e``; with the continuous matrices the first is the outer-loop
    law of the ideal loop and the second is ``xi'`` (instead of ``xi+``), so
    the law is written once, in :mod:`flatdesign.control.controller`.
    """

    Ad: np.ndarray
    Bd: np.ndarray
    Cd: np.ndarray
    Dd: np.ndarray
    k_velocity: float
    outer_order: int

    @property
    def outer(self):  # outer_loop_command takes a config with ``outer`` and ``outer_order``
        return self


def _continuous_rhs(design):
    import control

    from flatdesign.control.outer_loop import split_improper
    G_p, (kv,) = split_improper(design.controller.transfer_function)
    real = control.ss(G_p)
    n = real.nstates
    loop = _ContinuousOuterLoop(np.asarray(real.A, dtype=float).reshape(n, n),
                                np.asarray(real.B, dtype=float).reshape(n, 1),
                                np.asarray(real.C, dtype=float).reshape(1, n),
                                np.asarray(real.D, dtype=float).reshape(1, 1), float(kv), n)
    x = ca.SX.sym("x", 4 + 2 * n)
    ref, dist, params = ca.SX.sym("ref", 6), ca.SX.sym("dist", 2), ca.SX.sym("params", 2)
    th, u = x[2], x[3]
    e = x[0:2] - ref[0:2]
    e_dot = inner_loop.flat_velocity_function()(th, u) - ref[2:4]
    # controller-state layout [u, xi_x, xi_y] = x[3:]
    a, xi_dot = outer_loop_command(loop, x[3:], e, e_dot, ref, dist)
    a_t, omega = inner_loop.feedback_function()(th, u, a)
    wheels = inner_loop.wheel_speed_function()(u, omega, params)
    pose_dot = inner_loop.model_b_function()(x[0:3], wheels, params)
    xdot = ca.vertcat(pose_dot, a_t, *xi_dot)
    return ca.Function("fd_continuous_loop", [x, ref, dist, params], [xdot, wheels, a],
                       ["x", "ref", "disturbance", "params"], ["x_dot", "wheels", "accel"]), n


def simulate_continuous(design, t_eval=None, disturbance=None, *, rtol: float = 1e-11,
                        atol: float = 1e-12) -> SimulationResult:
    """Ideal continuous-time two-loop controller on model B (no sampling, no saturation).

    Parameters
    ----------
    design : Design
        Robot, reference, ``G``, initial state; the sample time is ignored
        except as the default output grid.
    t_eval : (N,) array, optional
        Output times; default ``design.sample_times()``.
    disturbance : callable, optional
        ``t -> (n_x, n_y)`` added to ``a`` (m/s^2); default none.
    rtol, atol : float
        :func:`scipy.integrate.solve_ivp` (DOP853) tolerances.

    Returns
    -------
    SimulationResult
        ``flags[:, 0]`` marks samples where the wheel speeds *would* exceed
        the limit (nothing is clipped); ``flags[:, 1]`` marks ``|u| < u_min``.

    Examples
    --------
    >>> from flatdesign.simulation.design import load_design
    >>> import dataclasses
    >>> d = dataclasses.replace(load_design("default"), duration=1.0)
    >>> simulate_continuous(d).error.shape
    (101, 2)
    """
    from scipy.integrate import solve_ivp
    f, n = _continuous_rhs(design)
    params = np.array(design.robot.params)
    ref_fn = design.reference.evaluate
    dist_fn = (lambda _t: (0.0, 0.0)) if disturbance is None else disturbance
    if not callable(dist_fn):
        raise ParameterTypeError(f"disturbance: expected a callable t -> (n_x, n_y), got {describe(disturbance)}")
    t = design.sample_times() if t_eval is None else np.asarray(t_eval, dtype=float)
    x0 = np.zeros(4 + 2 * n)
    x0[0:3] = design.initial.pose
    x0[3] = design.initial.speed
    if abs(x0[3]) < design.controller.u_min:
        raise ParameterError(f"initial.speed: the ideal continuous loop divides by u; expected "
                             f"|speed| >= u_min = {design.controller.u_min} m/s, got {x0[3]!r}")

    def rhs(ti, x):
        return np.array(f(x, ref_fn([ti])[0], dist_fn(ti), params)[0]).reshape(-1)

    sol = solve_ivp(rhs, (t[0], t[-1]), x0, method="DOP853", t_eval=t, rtol=rtol, atol=atol)
    if not sol.success:
        raise ParameterError(f"design: the continuous simulation failed: {sol.message}")
    X = sol.y.T
    ref = ref_fn(t)
    dist = np.array([dist_fn(ti) for ti in t], dtype=float).reshape(t.size, 2)
    fm = f.map(t.size)
    _, W, A = fm(X.T, ref.T, dist.T, np.tile(params[:, None], (1, t.size)))
    wheels, accel = np.array(W).T, np.array(A).T
    flags = np.column_stack([np.max(np.abs(wheels), axis=1) > design.robot.wheel_speed_max,
                             np.abs(X[:, 3]) < design.controller.u_min])
    return SimulationResult(t, X[:, 0:3], ref, wheels, flags, accel, X[:, 3], X[:, 0:2] - ref[:, 0:2],
                            design.robot.wheel_speed_max)


# --------------------------------------------------------------------------- fitting gains to reported figures

def fit_pd_gains(design, targets: dict, x0=(0.05, 2.0), maxiter: int = 80, weights=None):
    """Fit PD gains ``(kp, kd)`` so the simulated metrics match reported figures.

    Minimizes ``sum w_k ((m_k - target_k) / target_k)^2`` over ``log kp, log kd``
    with Nelder-Mead (deterministic, so the fit is reproducible), each
    evaluation a full :func:`simulate` run of ``design`` with a PD loop.
    Used to fit the gains the article leaves out (``paper`` design).

    Parameters
    ----------
    design : Design
    targets : dict
        Metric name (see :mod:`flatdesign.simulation.metrics`) -> reported value.
    x0 : (kp, kd)
        Starting gains.
    weights : dict, optional
        Metric name -> weight ``w_k`` (default 1).
    maxiter : int

    Returns
    -------
    (kp, kd, metrics) : tuple
    """
    import dataclasses

    from scipy.optimize import minimize

    from flatdesign.simulation.metrics import simulation_metrics

    def run(z):
        kp, kd = np.exp(z)
        ctl = dataclasses.replace(design.controller, type="pd", kp=float(kp), kd=float(kd))
        return simulation_metrics(simulate(dataclasses.replace(design, controller=ctl)))

    def cost(z):
        m = run(z)
        w = weights or {}
        return sum(w.get(k, 1.0) * ((m[k] - v) / v) ** 2 for k, v in targets.items())

    sol = minimize(cost, np.log(np.asarray(x0, dtype=float)), method="Nelder-Mead",
                   options={"maxiter": maxiter, "xatol": 1e-3, "fatol": 1e-6})
    kp, kd = (float(v) for v in np.exp(sol.x))
    return kp, kd, run(sol.x)
