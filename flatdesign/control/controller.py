"""The sampled two-loop controller (article, Fig. 12) as one CasADi function.

One controller step, at sample ``k``, from the measured pose and the reference:

1. **Outer loop** (linear, per axis, discretized): ``a = p_d'' + G[p - p_d]``,
   realized as ``a = p_d'' + Cd xi + Dd e + k_v e'`` with ``xi+ = Ad xi + Bd e``.
   The velocity error ``e' = u n(theta) - p_d'`` comes from the prolongation
   state ``u`` and the measured heading, so ``G`` may be improper by one.
   A disturbance ``n`` is added to ``a`` here, as in Fig. 12.
2. **Zero-speed guard**: ``rho`` divides by ``u``; it is evaluated at
   ``u_g = sign(u) max(|u|, u_min)`` (the design direction's sign at ``u = 0``).
3. **Inner loop** (nonlinear): ``(a_t, omega) = rho(theta, u_g, a)``, then wheel
   speeds of model B from ``(u, omega)``. Both come from the derivation.
4. **Saturation**: if a wheel exceeds the limit, both wheels are scaled by the
   same factor ``k < 1``, which keeps the curvature ``omega / v``.
5. **Anti-windup**: the speed state follows the speed actually applied,
   ``u+ = k u + Ts a_t``, and the outer-loop state is frozen while saturated
   (conditional integration).
6. **Overflow check**: a huge but finite input (``p_d'' = 1e308``, a pose of
   ``1e308``) overflows inside the step to Inf/NaN, which the clamps of steps 4
   and 5 would turn into bounded garbage (full reverse in answer to a huge
   forward request). So the step is *valid* only if ``|a_x|, |a_y|, |a_t|,
   |omega|`` and both commanded wheel speeds are below :data:`OVERFLOW_LIMIT`
   (``1e30``; NaN compares false, so it is invalid too). An invalid step is
   bad input, exactly like NaN/Inf in C (``FD_BAD_INPUT``): the state is left
   unchanged, the wheels are ``(0, 0)`` and the flags ``[0, 0]``, so the next
   normal sample continues as if the bad one had never been seen.

Interface rule: every CasADi *step function* in flatdesign (this one, the
baselines of :mod:`flatdesign.plants.ddwmr_baselines`, anything given to
:class:`flatdesign.simulation.simulator.CasadiStepController`) has the same five outputs
``(state_next, wheels, flags, accel, valid)``, in that order and with those
names, and every consumer (Python runtime, simulator fast path, Monte Carlo
kernel, C export) unpacks all five; :class:`~flatdesign.simulation.simulator.CasadiStepController`
refuses any other outputs. :func:`overflow_guard` applies the rule above to
any step. The C export generates the step with ``select_invalid=False`` and
its wrapper applies the rule (``valid < 0.5``: ``FD_BAD_INPUT``, wheels 0,
state not written), which is what :class:`SampledController` does as well.

Because the whole step is a CasADi function of the derived ``rho``, the
simulator runs exactly what :mod:`flatdesign.export.c_export` writes to C.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from flatdesign.control import inner_loop
from flatdesign.errors import ParameterError, ParameterTypeError, describe

#: An intermediate of the step (``a``, ``a_t``, ``omega``, wheel command) at or
#: above this magnitude makes the step invalid (bad input). Far above any
#: physical value, far below the float/double overflow (3.4e38 / 1.8e308), and
#: exact enough as a ``float`` literal for ``export-c --float``.
OVERFLOW_LIMIT = 1e30

#: Output names of every step function (see the module docstring).
STEP_OUTPUTS = ("state_next", "wheels", "flags", "accel", "valid")


def _positive(name, value):
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ParameterTypeError(f"{name}: expected a number, got {describe(value)}")
    if not (np.isfinite(value) and value > 0):
        raise ParameterError(f"{name}: expected a positive finite number, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class ControllerConfig:
    """Everything a controller step needs; SI units, validated on creation.

    Parameters
    ----------
    wheel_radius, track_width : float
        Model-B parameters the controller assumes (m).
    wheel_speed_max : float
        Wheel angular-speed limit (rad/s).
    outer : DiscreteOuterLoop
        Discretized outer loop (:func:`flatdesign.control.outer_loop.discretize`),
        with ``Ad, Bd, Cd, Dd, k_velocity, Ts``.
    u_min : float
        Zero-speed guard (m/s): ``rho`` never divides by less than this.
    direction : int
        +1 forward, -1 reverse: the guard's sign when ``u`` is exactly 0.
    """

    wheel_radius: float
    track_width: float
    wheel_speed_max: float
    outer: object
    u_min: float = 0.02
    direction: int = 1

    def __post_init__(self):
        for name in ("wheel_radius", "track_width", "wheel_speed_max", "u_min"):
            object.__setattr__(self, name, _positive(name, getattr(self, name)))
        if self.direction not in (1, -1):
            raise ParameterError(f"direction: expected +1 or -1, got {self.direction!r}")
        for field in ("Ad", "Bd", "Cd", "Dd", "k_velocity", "Ts"):
            if not hasattr(self.outer, field):
                raise ParameterTypeError(f"outer: expected a DiscreteOuterLoop with {field}, got {describe(self.outer)}")
        _positive("outer.Ts", self.outer.Ts)

    @property
    def sample_time(self) -> float:
        return float(self.outer.Ts)

    @property
    def outer_order(self) -> int:
        return int(np.asarray(self.outer.Ad).shape[0])

    @property
    def state_size(self) -> int:
        """Controller state: ``[u, xi_x (n), xi_y (n)]``."""
        return 1 + 2 * self.outer_order

    @cached_property
    def step_function(self) -> ca.Function:
        return controller_step_function(self)

    def initial_state(self, initial_speed: float = 0.0) -> np.ndarray:
        if not np.isfinite(initial_speed):
            raise ParameterError(f"initial_speed: expected a finite speed in m/s, got {initial_speed!r}")
        state = np.zeros(self.state_size)
        state[0] = initial_speed
        return state


def outer_loop_command(config: ControllerConfig, state, e, e_dot, ref, dist):
    """Per axis ``a = p_d'' + Cd xi + Dd e + k_v e' + n`` and ``xi+ = Ad xi + Bd e`` (CasADi SX)."""
    n = config.outer_order
    outer = config.outer
    Ad = ca.DM(np.asarray(outer.Ad, dtype=float).reshape(n, n))
    Bd = ca.DM(np.asarray(outer.Bd, dtype=float).reshape(n, 1))
    Cd = ca.DM(np.asarray(outer.Cd, dtype=float).reshape(1, n))
    Dd = float(np.asarray(outer.Dd, dtype=float).reshape(-1)[0])
    kv = float(outer.k_velocity)
    accel, xi_next = [], []
    for axis in range(2):
        xi = state[1 + axis * n: 1 + (axis + 1) * n]
        out = Dd * e[axis] + kv * e_dot[axis]
        if n:
            out += ca.mtimes(Cd, xi)
            xi_next.append(ca.mtimes(Ad, xi) + Bd * e[axis])
        accel.append(ref[4 + axis] + out + dist[axis])
    return ca.vertcat(*accel), xi_next


def saturate(wheels_cmd, w_max: float):
    """Scale both wheels by one factor so the faster one meets ``w_max`` (keeps the curvature).

    Returns ``(wheels, scale, saturated)`` as CasADi SX; ``scale = 1`` within the limit.
    """
    peak = ca.fmax(ca.fabs(wheels_cmd[0]), ca.fabs(wheels_cmd[1]))
    scale = w_max / ca.fmax(peak, w_max)  # never divides by zero
    # scale * peak can round one ulp above the limit; the clamp makes the limit exact.
    wheels = ca.fmin(ca.fmax(scale * wheels_cmd, -w_max), w_max)
    return wheels, scale, peak > w_max


def moderate(values) -> ca.SX:
    """1 if every entry of ``values`` (SX scalars or vectors) is below :data:`OVERFLOW_LIMIT` in magnitude.

    NaN compares false, so a NaN entry gives 0 as well. The 0/1 comparisons are
    multiplied rather than and-ed: exact, branch-free, and CasADi writes ``&&``
    on reals, which clang's ``-Wfloat-conversion`` rejects in the exported C.
    """
    valid = None
    for value in values:
        for entry in ca.vertsplit(ca.vec(value)):
            ok = ca.fabs(entry) < OVERFLOW_LIMIT
            valid = ok if valid is None else valid * ok
    return valid


def overflow_guard(valid, state, state_next, wheels, flags):
    """Apply the bad-input rule: if not ``valid``, keep ``state`` and give zero wheels and flags.

    CasADi's SX ``if_else`` evaluates both branches as ``(c ? x : 0) + (c ? 0 : y)``:
    the rejected branch contributes an exact 0 whatever it holds (NaN included),
    so the selected value comes out unchanged (only a ``-0.0`` can become ``+0.0``;
    the runtimes therefore keep their own state copy on invalid steps).
    """
    zeros = lambda x: ca.DM.zeros(x.shape)  # noqa: E731 - local shorthand
    return (ca.if_else(valid, state_next, state), ca.if_else(valid, wheels, zeros(wheels)),
            ca.if_else(valid, flags, zeros(flags)))


def step_function_outputs(step: ca.Function, what: str = "step_function") -> ca.Function:
    """Check that ``step`` follows the five-output interface; return it."""
    if not isinstance(step, ca.Function):
        raise ParameterTypeError(f"{what}: expected a casadi.Function, got {describe(step)}")
    if tuple(step.name_out()) != STEP_OUTPUTS:
        raise ParameterTypeError(f"{what}: expected the outputs {list(STEP_OUTPUTS)}, "
                                 f"got {step.name_out()}")
    return step


def controller_step_function(config: ControllerConfig, select_invalid: bool = True) -> ca.Function:
    """Build ``fd_controller_step(state, pose, ref, disturbance) -> (state_next, wheels, flags, accel, valid)``.

    ``flags = [saturated, singular]`` as 0/1; ``accel`` is the commanded ``a``
    as computed (huge or NaN when ``valid`` is 0); ``valid`` is 1, or 0 when an
    intermediate overflowed (see the module docstring: then ``state_next =
    state``, ``wheels = 0``, ``flags = 0``).

    ``select_invalid=False`` leaves out those three selections (the outputs
    are then meaningless when ``valid`` is 0; identical otherwise). Only for
    a caller that applies the rule itself, as the C wrapper does: on
    ``valid < 0.5`` it returns ``FD_BAD_INPUT`` without reading them, and a
    select per output would cost the exported step ~15 % of its time.
    """
    n = config.outer_order
    Ts = config.sample_time
    params = ca.DM([config.wheel_radius, config.track_width])

    state = ca.SX.sym("state", config.state_size)
    pose = ca.SX.sym("pose", 3)
    ref = ca.SX.sym("ref", 6)
    dist = ca.SX.sym("disturbance", 2)
    u = state[0]
    theta = pose[2]
    e = pose[0:2] - ref[0:2]
    e_dot = inner_loop.flat_velocity_function()(theta, u) - ref[2:4]

    a, xi_next = outer_loop_command(config, state, e, e_dot, ref, dist)

    u_min, sgn = config.u_min, float(config.direction)
    # Both branches of if_else are evaluated: each one is finite by construction.
    u_guarded = ca.if_else(u > 0, ca.fmax(u, u_min), ca.if_else(u < 0, ca.fmin(u, -u_min), sgn * u_min))
    singular = ca.fabs(u) < u_min

    a_t, omega = inner_loop.feedback_function()(theta, u_guarded, a)
    wheels_cmd = inner_loop.wheel_speed_function()(u, omega, params)
    wheels, scale, saturated = saturate(wheels_cmd, config.wheel_speed_max)

    # Anti-windup: u follows the applied speed; it can never exceed the rim speed r w_max,
    # so a wild input (e.g. p_d'' = 1e308) cannot leave u far off for the next samples.
    v_max = config.wheel_radius * config.wheel_speed_max
    u_next = ca.fmin(ca.fmax(scale * u + Ts * a_t, -v_max), v_max)

    # Overflow is bad input: keep the state, stop the wheels (module docstring, step 6).
    # No division uses the rejected values: u_guarded keeps rho's divisor away from 0
    # and saturate divides by fmax(peak, w_max) >= w_max (or by NaN/Inf, never by 0).
    valid = moderate([a, a_t, omega, wheels_cmd])
    # overflow_guard(valid, ...) of the plain step, with one select per state entry:
    # xi integrates only when valid and not saturated (conditional integration).
    integrate = valid * (1 - saturated) if select_invalid else 1 - saturated
    parts = [ca.if_else(valid, u_next, u) if select_invalid else u_next]
    for axis, xi_n in enumerate(xi_next):
        parts.append(ca.if_else(integrate, xi_n, state[1 + axis * n: 1 + (axis + 1) * n]))
    state_next = ca.vertcat(*parts)
    flags = ca.vertcat(saturated, singular)
    if select_invalid:
        wheels = ca.if_else(valid, wheels, ca.DM.zeros(2))
        flags = ca.if_else(valid, flags, ca.DM.zeros(2))
    return ca.Function("fd_controller_step", [state, pose, ref, dist], [state_next, wheels, flags, a, valid],
                       ["state", "pose", "ref", "disturbance"], list(STEP_OUTPUTS))


class SampledController:
    """Python runtime of the controller: the CasADi step plus its state.

    Any object with ``reset(initial_speed)`` and
    ``step(pose, ref, disturbance) -> (wheels, flags)`` can stand in for it in
    the simulator (the compiled C controller does).

    Bad input follows the C contract (``FD_BAD_INPUT``): if the step is not
    valid (NaN/Inf anywhere in the inputs, or an overflow, see the module
    docstring), ``step`` returns wheels ``(0, 0)`` and flags ``[False, False]``,
    leaves :attr:`state` unchanged and sets :attr:`last_valid` to False.

    Attributes
    ----------
    state : ndarray
        ``[u, xi_x, xi_y]``.
    last_valid : bool
        False after a step rejected as bad input (``FD_BAD_INPUT`` in C).
    """

    def __init__(self, config: ControllerConfig):
        self.config = config
        self._step = config.step_function
        self.state = config.initial_state(0.0)
        self.last_valid = True

    def reset(self, initial_speed: float = 0.0) -> None:
        self.state = self.config.initial_state(initial_speed)
        self.last_valid = True

    def step(self, pose, ref, disturbance=(0.0, 0.0)):
        state_next, wheels, flags, _, valid = self._step(self.state, pose, ref, disturbance)
        self.last_valid = float(valid) > 0.5
        if not self.last_valid:
            # the step already selects state/0/0; not copying makes "unchanged" exact (-0.0 too)
            return np.zeros(2), np.zeros(2, dtype=bool)
        self.state = np.array(state_next).reshape(-1)
        return np.array(wheels).reshape(-1), np.array(flags).reshape(-1).astype(bool)
