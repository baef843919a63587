"""The sampled two-loop controller (article, Fig. 12) of any flat plant, as one CasADi function.

One controller step at sample ``k``, from the measured plant state ``x`` and
the reference jet ``y_d, ..., y_d^(r)`` (the plant's relative degree ``r``,
the same on each of its ``m`` flat-output channels):

1. **Outer loop** (linear, per channel, discretized):
   ``v = y_d^(r) + Cd xi + Dd e + k_1 e' + ... + k_{r-1} e^(r-1) + n`` with
   ``xi+ = Ad xi + Bd e`` (:class:`~flatdesign.control.outer_loop.DiscreteOuterLoop`).
   The error derivatives ``e^(j) = y^(j) - y_d^(j)`` come from the flat
   coordinates of the measured state and the prolongation states (for the
   differential-drive robot ``y' = u n(theta)``), so ``G`` may be improper by up to ``r - 1``
   degrees. A disturbance ``n`` is added to the command here, as in Fig. 12.
2. **Singularity guard**: ``rho`` divides by the plant's guarded quantity
   ``q`` (:class:`~flatdesign.symbolic.plant.SingularityGuard`, a wheeled robot's
   speed ``u``); it is evaluated at ``sign(q) max(|q|, floor)`` (the design
   direction's sign at ``q = 0``).
3. **Inner loop** (nonlinear): ``w = rho(x, zeta, v)``, the plant inputs
   (a prolongation state, or a ``w`` entry) and the actuator commands from
   the inverse actuator model. All from the derivation.
4. **Saturation** within the actuator limits, by the plant's rule:
   ``"scale"`` multiplies every actuator by one factor ``k < 1`` (for a
   differential drive it keeps the curvature), ``"clip"`` clips each on its own.
5. **Anti-windup**: a prolongation state that carries a plant input follows
   the input actually applied, ``zeta+ = u_applied + Ts zeta'``, bounded by
   what the actuators can deliver (e.g. a rim speed ``r w_max``); the
   outer-loop state is frozen while saturated (conditional integration) and
   its contribution ``|Cd xi|`` is bounded by :attr:`ControllerConfig.integral_limit`.
6. **Bad input**: the step is *valid* only if every input and the
   intermediates ``v``, ``w`` and the actuator commands are below
   :data:`OVERFLOW_LIMIT` (``1e30``) in magnitude (NaN compares false), and
   the measured flat output moved no more since the last accepted sample than
   the plant can (:attr:`ControllerConfig.jump_limit`). An invalid step
   leaves the state unchanged (only the counter of samples since the last
   accepted measurement advances, so that a measurement that stays away is
   accepted once the plant could have got there), the actuators are 0 and
   the flags 0, so the next normal sample continues as if the bad one had
   never been seen.

Interface rule: every CasADi *step function* in flatdesign (this one, the
plants' baseline controllers, anything given to
:class:`flatdesign.simulation.simulator.CasadiStepController`) has the inputs
``(state, plant_state, ref, disturbance)`` and the five outputs
``(state_next, actuators, flags, command, valid)``, in that order and with
those names; ``flags = [saturated, singular, implausible]``, ``state[0:n_zeta]``
the prolongation states. :func:`overflow_guard` applies the rule above to
any step. The C export generates the step with ``select_invalid=False`` and
its wrapper applies the rule (``valid < 0.5``: ``FD_BAD_INPUT``), which is
what :class:`SampledController` does as well.

Because the whole step is a CasADi function of the derived ``rho``, the
simulator runs exactly what :mod:`flatdesign.export.c_export` writes to C.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import casadi as ca
import numpy as np

from flatdesign.control.actuator_ranges import ActuatorRanges
from flatdesign.control.inner_loop import inner_loop
from flatdesign.errors import ParameterError, ParameterTypeError, describe
from flatdesign.symbolic.plant import PlantModel
from flatdesign.validation import check_real

#: An intermediate of the step (command, ``w``, actuator command) or an input at or
#: above this magnitude makes the step invalid (bad input). Far above any
#: physical value, far below the float/double overflow (3.4e38 / 1.8e308), and
#: exact enough as a ``float`` literal for ``export-c --float``.
OVERFLOW_LIMIT = 1e30

#: Input and output names of every step function (see the module docstring).
STEP_INPUTS = ("state", "plant_state", "ref", "disturbance")
STEP_OUTPUTS = ("state_next", "actuators", "flags", "command", "valid")
#: Entries of the ``flags`` output.
FLAG_NAMES = ("saturated", "singular", "implausible")

#: Initial value of the counter of samples since the last accepted measurement:
#: "no measurement yet", so that the first one is always accepted.
AGE_NEVER = 1e12
#: Default margin of the plausibility check (m): measurement noise and model mismatch.
DEFAULT_JUMP_MARGIN = 0.05


def derivative_gains(outer) -> tuple:
    """``(k_1, ..., k_{r-1})`` of a discrete outer loop (gains on ``e', ..., e^(r-1)``)."""
    gains = getattr(outer, "k_derivatives", None)
    if gains is None:  # a loop of order 2 written before k_derivatives existed
        gains = (outer.k_velocity,)
    return tuple(float(k) for k in gains)


@dataclass(frozen=True)
class ControllerConfig:
    """Everything a controller step needs; SI units, validated on creation.

    Parameters
    ----------
    model : PlantModel
        The plant (its derivation gives the inner loop).
    params : sequence of float
        The controller's values of ``FlatPlant.parameters`` (physical
        parameters and actuator limits), in that order.
    outer : DiscreteOuterLoop
        The discretized outer loop, the same on every channel; its order must
        be the plant's relative degree.
    guard_floor : float, optional
        Floor of the guarded quantity (default: the plant's).
    direction : int
        +1 or -1: the guard's sign when the guarded quantity is exactly 0.
    flat_speed_bound : float
        Largest speed of the flat output (e.g. m/s) the plant can reach: with
        ``jump_margin`` it makes the plausibility check,
        ``|y - y_last| <= flat_speed_bound Ts (age + 1) + jump_margin``.
    jump_margin : float
        Margin (flat-output units) for noise and mismatch in that check.
    integral_limit : float or None
        Bound on the outer-loop state's contribution ``|Cd xi|`` to the
        command, per channel (``None``: unbounded).
    """

    model: PlantModel
    params: tuple
    outer: object
    guard_floor: float | None = None
    direction: int = 1
    flat_speed_bound: float = math.inf
    jump_margin: float = DEFAULT_JUMP_MARGIN
    integral_limit: float | None = None
    inner: object = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        if not isinstance(self.model, PlantModel):
            raise ParameterTypeError(f"model: expected a PlantModel, got {describe(self.model)}")
        inner = inner_loop(self.model)
        object.__setattr__(self, "inner", inner)
        params = inner.parameter_vector(self.params)
        for key, value in zip(self.model.parameter_keys, params):
            check_real(f"params.{key}", value, positive=True)
        object.__setattr__(self, "params", tuple(float(v) for v in params))
        guard = self.model.plant.guard
        floor = self.guard_floor if self.guard_floor is not None else (guard.floor if guard else None)
        object.__setattr__(self, "guard_floor",
                           None if floor is None else check_real("guard_floor", floor, positive=True))
        if self.direction not in (1, -1) or isinstance(self.direction, bool):
            raise ParameterError(f"direction: expected +1 or -1, got {self.direction!r}")
        for name in ("Ad", "Bd", "Cd", "Dd", "Ts"):
            if not hasattr(self.outer, name):
                raise ParameterTypeError(f"outer: expected a DiscreteOuterLoop with {name}, got {describe(self.outer)}")
        check_real("outer.Ts", self.outer.Ts, "s", positive=True)
        order = len(derivative_gains(self.outer)) + 1
        if order != inner.order:
            raise ParameterError(f"outer: expected an outer loop of order {inner.order} (the relative degree of "
                                 f"plant {self.model.name}), got one of order {order}")
        bound = self.flat_speed_bound  # math.inf (the default): no bound
        object.__setattr__(self, "flat_speed_bound", math.inf if isinstance(bound, float) and bound == math.inf
                           else check_real("flat_speed_bound", bound, positive=True))
        object.__setattr__(self, "jump_margin", check_real("jump_margin", self.jump_margin, positive=True))
        if self.integral_limit is not None:
            object.__setattr__(self, "integral_limit", check_real("integral_limit", self.integral_limit, positive=True))
        inner.ranges(np.array(self.params))  # the plant must declare its limits

    # ------------------------------------------------------------------ sizes and layout

    @property
    def sample_time(self) -> float:
        return float(self.outer.Ts)

    @property
    def order(self) -> int:
        return self.inner.order

    @property
    def outer_order(self) -> int:
        """Outer-loop states per channel."""
        return int(np.asarray(self.outer.Ad).shape[0])

    @property
    def n_prolongation(self) -> int:
        return len(self.inner.prolongation_states)

    @property
    def state_size(self) -> int:
        """Controller state: ``[zeta (n_zeta), xi (m x n_outer), y_last (m), age]``."""
        m = self.inner.flat_dimension
        return self.n_prolongation + m * self.outer_order + m + 1

    @property
    def state_layout(self) -> dict:
        """``{"zeta", "xi", "y_last", "age"}`` -> ``slice`` of the state vector."""
        nz, m, n = self.n_prolongation, self.inner.flat_dimension, self.outer_order
        return {"zeta": slice(0, nz), "xi": slice(nz, nz + m * n), "y_last": slice(nz + m * n, nz + m * n + m),
                "age": slice(nz + m * n + m, nz + m * n + m + 1)}

    @cached_property
    def ranges(self) -> ActuatorRanges:
        """The actuators' ranges (``low_i <= act_i <= high_i``)."""
        return self.inner.ranges(np.array(self.params))

    @cached_property
    def carried_bounds(self) -> dict:
        """Prolongation state -> the largest magnitude of the plant input it carries."""
        return self.inner.carried_input_bounds(np.array(self.params))

    @cached_property
    def carried_ranges(self) -> dict:
        """Prolongation state -> ``(low, high)`` of the plant input it carries (the anti-windup clamp)."""
        return self.inner.carried_input_ranges(np.array(self.params))

    @cached_property
    def step_function(self) -> ca.Function:
        return controller_step_function(self)

    def initial_state(self, prolongation=None) -> np.ndarray:
        """State at rest: ``zeta`` given (clamped to what the actuators can deliver), ``xi = 0``, no measurement yet.

        ``prolongation`` is the vector of prolongation states, or one number
        for a plant with a single one (e.g. an initial speed).
        """
        zeta = np.zeros(self.n_prolongation)
        if prolongation is not None:
            values = np.atleast_1d(np.asarray(prolongation, dtype=float)).reshape(-1)
            if values.shape != zeta.shape:
                raise ParameterError(f"prolongation: expected {zeta.size} values "
                                     f"({', '.join(self.inner.prolongation_names)}), got {values.size}")
            if not np.all(np.isfinite(values)):
                raise ParameterError(f"prolongation: expected finite values, got {values.tolist()}")
            zeta = values
        zeta = self.clamp_prolongation(zeta)
        state = np.zeros(self.state_size)
        state[self.state_layout["zeta"]] = zeta
        state[self.state_layout["age"]] = AGE_NEVER
        return state

    def clamp_prolongation(self, zeta) -> np.ndarray:
        """Clamp the states that carry a plant input to what the actuators can deliver."""
        out = np.array(zeta, dtype=float)
        for i, s in enumerate(self.inner.prolongation_states):
            carried = self.carried_ranges.get(s)
            if carried is not None:
                out[i] = min(max(out[i], carried[0]), carried[1])
        return out


# --------------------------------------------------------------------------- building blocks

def outer_loop_command(outer, xi, e_jet, top, dist, m: int, order: int):
    """Per channel ``v = y_d^(r) + Cd xi + Dd e + sum_j k_j e^(j) + n`` and ``Ad xi + Bd e`` (CasADi).

    ``xi`` is a list of ``m`` state vectors, ``e_jet`` the errors
    derivative-major (``e_jet[j m + i] = e_i^(j)``), ``top`` the reference's
    ``y_d^(r)`` (``m``), ``dist`` the disturbance (``m``). With continuous
    matrices the second output is ``xi'`` instead of ``xi+``, so the law is
    written once for the sampled controller and the ideal continuous loop.
    """
    n = int(np.asarray(outer.Ad).shape[0])
    Ad = ca.DM(np.asarray(outer.Ad, dtype=float).reshape(n, n))
    Bd = ca.DM(np.asarray(outer.Bd, dtype=float).reshape(n, 1))
    Cd = ca.DM(np.asarray(outer.Cd, dtype=float).reshape(1, n))
    Dd = float(np.asarray(outer.Dd, dtype=float).reshape(-1)[0])
    gains = derivative_gains(outer)
    command, xi_next = [], []
    for i in range(m):
        out = Dd * e_jet[i]
        for j, k in enumerate(gains[:order - 1], start=1):
            out += k * e_jet[j * m + i]
        if n:
            out += ca.mtimes(Cd, xi[i])
            xi_next.append(ca.mtimes(Ad, xi[i]) + Bd * e_jet[i])
        command.append(top[i] + out + dist[i])
    return ca.vertcat(*command), xi_next


def saturate(commands, ranges, rule: str = "scale"):
    """Bring actuator ``commands`` within their ``ranges``; returns ``(actuators, scale, saturated)`` (SX).

    ``ranges`` is an :class:`~flatdesign.control.actuator_ranges.ActuatorRanges`
    (or, for ``|act_i| <= limits_i``, the limits). ``"scale"``: one factor
    ``scale <= 1`` for all (``scale = 1`` within the ranges), so the
    direction of the actuator vector is kept; ``"clip"``: each clipped on
    its own (``scale`` is then 1). A final clamp makes the range exact,
    since ``scale * command`` can round one ulp beyond it.
    """
    if not isinstance(ranges, ActuatorRanges):
        ranges = ActuatorRanges.symmetric(ranges)
    cmds = ca.vertsplit(ca.vec(commands))
    if len(cmds) != ranges.size:
        raise ParameterError(f"commands: expected {ranges.size} actuator commands, got {len(cmds)}")
    if ranges.is_symmetric():
        return _saturate_symmetric(cmds, list(ranges.high), rule)
    lows, highs = list(ranges.low), list(ranges.high)
    if rule == "scale" and not all(lo <= 0.0 <= hi for lo, hi in zip(lows, highs)):
        raise ParameterError(f"ranges: the rule 'scale' brings the commands towards zero; expected ranges that "
                             f"hold zero, got {ranges.as_json()}")
    if rule == "scale":
        # Per actuator the factor that brings it within its bound on its side; no division by zero or by a
        # denominator that could be zero: a zero bound gives the factor 0 for a command beyond it.
        scale = ca.SX(1.0)
        for c, lo, hi in zip(cmds, lows, highs):
            up = hi / ca.fmax(c, hi) if hi > 0.0 else ca.if_else(c > 0.0, 0.0, 1.0)
            down = lo / ca.fmin(c, lo) if lo < 0.0 else ca.if_else(c < 0.0, 0.0, 1.0)
            scale = ca.fmin(scale, ca.fmin(up, down))
        saturated = scale < 1.0
        applied = [ca.fmin(ca.fmax(scale * c, lo), hi) for c, lo, hi in zip(cmds, lows, highs)]
    elif rule == "clip":
        scale = ca.SX(1.0)
        applied = [ca.fmin(ca.fmax(c, lo), hi) for c, lo, hi in zip(cmds, lows, highs)]
        saturated = None
        for c, lo, hi in zip(cmds, lows, highs):
            beyond = ca.logic_or(c > hi, c < lo)
            saturated = beyond if saturated is None else ca.logic_or(saturated, beyond)
        saturated = ca.if_else(saturated, 1.0, 0.0)
    else:
        raise ParameterError(f"rule: expected 'scale' or 'clip', got {describe(rule)}")
    return ca.vertcat(*applied), scale, saturated


def _saturate_symmetric(cmds, lims, rule):
    """:func:`saturate` for ``|act_i| <= lims_i``: the expressions (and so the exported C) of symmetric limits."""
    if rule == "scale":
        if all(v == lims[0] for v in lims):
            # Equal limits: w_max / max(peak, w_max), no division per actuator.
            peak = ca.fabs(cmds[0])
            for c in cmds[1:]:
                peak = ca.fmax(peak, ca.fabs(c))
            scale = lims[0] / ca.fmax(peak, lims[0])  # never divides by zero
            saturated = peak > lims[0]
        else:
            ratio = ca.fabs(cmds[0]) / lims[0]
            for c, lim in zip(cmds[1:], lims[1:]):
                ratio = ca.fmax(ratio, ca.fabs(c) / lim)
            scale = 1.0 / ca.fmax(ratio, 1.0)
            saturated = ratio > 1.0
        applied = [ca.fmin(ca.fmax(scale * c, -lim), lim) for c, lim in zip(cmds, lims)]
    elif rule == "clip":
        scale = ca.SX(1.0)
        applied = [ca.fmin(ca.fmax(c, -lim), lim) for c, lim in zip(cmds, lims)]
        saturated = ca.fabs(cmds[0]) > lims[0]
        for c, lim in zip(cmds[1:], lims[1:]):
            saturated = ca.logic_or(saturated, ca.fabs(c) > lim)
        saturated = ca.if_else(saturated, 1.0, 0.0)
    else:
        raise ParameterError(f"rule: expected 'scale' or 'clip', got {describe(rule)}")
    return ca.vertcat(*applied), scale, saturated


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


def overflow_guard(valid, state, state_next, actuators, flags):
    """Apply the bad-input rule: if not ``valid``, keep ``state`` and give zero actuators and flags.

    CasADi's SX ``if_else`` evaluates both branches as ``(c ? x : 0) + (c ? 0 : y)``:
    the rejected branch contributes an exact 0 whatever it holds (NaN included),
    so the selected value comes out unchanged (only a ``-0.0`` can become ``+0.0``;
    the runtimes therefore keep their own state copy on invalid steps).
    """
    zeros = lambda x: ca.DM.zeros(x.shape)  # noqa: E731 - local shorthand
    return (ca.if_else(valid, state_next, state), ca.if_else(valid, actuators, zeros(actuators)),
            ca.if_else(valid, flags, zeros(flags)))


def step_function_outputs(step: ca.Function, what: str = "step_function") -> ca.Function:
    """Check that ``step`` follows the step-function interface; return it."""
    if not isinstance(step, ca.Function):
        raise ParameterTypeError(f"{what}: expected a casadi.Function, got {describe(step)}")
    if tuple(step.name_out()) != STEP_OUTPUTS:
        raise ParameterTypeError(f"{what}: expected the outputs {list(STEP_OUTPUTS)}, got {step.name_out()}")
    return step


def _wrapped(angle):
    """``angle`` reduced to ``[-pi, pi)``: ``angle - 2 pi floor((angle + pi) / (2 pi))`` (unchanged in range)."""
    turns = ca.floor((angle + math.pi) / (2 * math.pi))
    return angle - (2 * math.pi) * turns


def _guarded(value, floor, sign):
    """``sign(q) max(|q|, floor)``, the design direction's sign at ``q = 0`` (both branches stay finite)."""
    return ca.if_else(value > 0, ca.fmax(value, floor),
                      ca.if_else(value < 0, ca.fmin(value, -floor), sign * floor))


def controller_step_function(config: ControllerConfig, select_invalid: bool = True) -> ca.Function:
    """Build ``fd_controller_step(state, plant_state, ref, disturbance) -> (state_next, actuators, flags, command, valid)``.

    ``select_invalid=False`` leaves out the selections of the bad-input rule
    on the actuators and flags (they are then meaningless when ``valid`` is
    0; identical otherwise). Only for a caller that applies the rule itself,
    as the C wrapper does: a select per output would cost the exported step
    ~15 % of its time. ``state_next`` is always selected (it carries the
    counter of the plausibility check).

    Parameters
    ----------
    config : ControllerConfig
        Plant, controller parameters, sampled outer loop, guard and
        plausibility bounds.
    select_invalid : bool
        Apply the bad-input rule to ``actuators`` and ``flags`` inside the
        function (zeros when ``valid`` is 0).

    Returns
    -------
    casadi.Function
        Named ``fd_controller_step``, with the inputs :data:`STEP_INPUTS`
        (the state of :attr:`ControllerConfig.state_layout`, the measured plant
        state, the reference jet, derivative-major, and the command
        disturbance per channel) and the outputs :data:`STEP_OUTPUTS`
        (``flags`` as in :data:`FLAG_NAMES`, ``valid`` 1 or 0).

    Examples
    --------
    >>> from flatdesign.simulation.design import load_design
    >>> step = controller_step_function(load_design("default").controller_config())
    >>> step.name(), step.name_in()
    ('fd_controller_step', ['state', 'plant_state', 'ref', 'disturbance'])
    >>> step.name_out()
    ['state_next', 'actuators', 'flags', 'command', 'valid']
    """
    loop = config.inner
    m, r = loop.flat_dimension, loop.order
    n_x, n_z, n_o = len(loop.plant_states), config.n_prolongation, config.outer_order
    Ts = config.sample_time
    params = ca.DM(list(config.params))
    layout = config.state_layout

    state = ca.SX.sym("state", config.state_size)
    x_raw = ca.SX.sym("plant_state", n_x)
    ref = ca.SX.sym("ref", loop.reference_size)
    dist = ca.SX.sym("disturbance", m)
    zeta = state[layout["zeta"]]
    xi = [state[layout["xi"].start + i * n_o: layout["xi"].start + (i + 1) * n_o] for i in range(m)]
    y_last, age = state[layout["y_last"]], state[layout["age"].start]

    # Angles enter only through sin and cos: reduce them to [-pi, pi) first, so that a heading that
    # grew without bound stays exact in float and libm never needs its large-argument reduction
    # (newlib's takes 416 B of stack on a Cortex-M4). Exact for angles already in range.
    angles = set(loop.plant.angles)
    x = ca.vertcat(*[_wrapped(x_raw[i]) if s in angles else x_raw[i] for i, s in enumerate(loop.plant_states)])

    # 1. Outer loop on the flat coordinates of the measured state.
    e_jet = loop.flat_coordinates(x, zeta, params) - ref[0:m * r]
    command, xi_next = outer_loop_command(config.outer, xi, e_jet, ref[m * r:], dist, m, r)

    # 2. Guard the quantity rho divides by; flag the samples where it acts.
    x_g, zeta_g, singular = x, zeta, ca.SX(0)
    guard = loop.plant.guard
    if guard is not None and config.guard_floor is not None:
        floor, sign = config.guard_floor, float(config.direction)
        if guard.quantity in loop.plant_states:
            k = loop.plant_states.index(guard.quantity)
            q = x[k]
            x_g = ca.vertcat(*[_guarded(q, floor, sign) if j == k else x[j] for j in range(n_x)])
        else:
            k = loop.prolongation_states.index(guard.quantity)
            q = zeta[k]
            zeta_g = ca.vertcat(*[_guarded(q, floor, sign) if j == k else zeta[j] for j in range(n_z)])
        singular = ca.fabs(q) < floor

    # 3. Inner loop; the plant inputs use the actual (unguarded) prolongation states, except in an actuator
    #    that divides by a carried input (InnerLoop.guarded_actuators): it reads them at the floor.
    w = loop.feedback(x_g, zeta_g, command, params)
    act_cmd = loop.guarded_actuator_commands(x, zeta, zeta_g, w, params)

    # 4. Saturation.
    act, _, saturated = saturate(act_cmd, config.ranges, loop.plant.saturation)

    # 5. Anti-windup: a carried input follows the applied one, within what the actuators deliver.
    u_applied = loop.actuator_map(x, act, params)
    zeta_dot = loop.prolongation_rates(x, zeta, w)
    # a state-dependent actuator model delivers what it can at the measured state
    carried_ranges = (loop.carried_range_expressions(x, params) if loop.state_dependent_actuators
                      else config.carried_ranges)
    index = {s: j for j, s in enumerate(loop.plant_inputs)}
    parts = []
    for i, s in enumerate(loop.prolongation_states):
        carried = loop.carried_inputs.get(s)
        if carried is None:
            parts.append(zeta[i] + Ts * zeta_dot[i])
        else:
            low, high = carried_ranges[s]
            parts.append(ca.fmin(ca.fmax(u_applied[index[carried]] + Ts * zeta_dot[i], low), high))
    zeta_next = ca.vertcat(*parts) if parts else ca.SX(0, 1)

    # 6. Validity: finite, moderate inputs and intermediates, and a plausible measurement.
    y = ca.vertcat(*[x[loop.plant_states.index(c)] for c in loop.flat_output])
    finite = moderate([state, x_raw, ref, dist, command, w, act_cmd])
    allowed = (config.flat_speed_bound * Ts * (age + 1) + config.jump_margin
               if math.isfinite(config.flat_speed_bound) else None)
    plausible = ca.SX(1) if allowed is None else ca.norm_2(y - y_last) <= allowed
    valid = finite * plausible
    integrate = valid * (1 - saturated)
    xi_parts = []
    for i in range(m):
        nxt = xi_next[i] if n_o else None
        if n_o and config.integral_limit is not None:
            nxt = _bounded_contribution(nxt, config.outer, config.integral_limit)
        if n_o:
            xi_parts.append(ca.if_else(integrate, nxt, xi[i]))
    # An implausible but finite measurement only advances the counter (capped: it never overflows).
    age_next = ca.if_else(valid, 0.0, ca.if_else(finite, ca.fmin(age + 1, AGE_NEVER), age))
    state_next = ca.vertcat(ca.if_else(valid, zeta_next, zeta), *xi_parts,
                            ca.if_else(valid, y, y_last), age_next)
    flags = ca.vertcat(saturated, singular, finite * (1 - plausible))
    if select_invalid:
        act = ca.if_else(valid, act, ca.DM.zeros(act.shape))
        flags = ca.vertcat(ca.if_else(valid, flags[0:2], ca.DM.zeros(2)), flags[2])
    return ca.Function("fd_controller_step", [state, x_raw, ref, dist], [state_next, act, flags, command, valid],
                       list(STEP_INPUTS), list(STEP_OUTPUTS))


def limit_check_function(config: ControllerConfig) -> ca.Function:
    """``fd_limit_check(state, plant_state, actuators) -> exceeded``: which monitored limits are crossed.

    ``exceeded[j]`` is 1 where monitored limit ``j`` (``FlatPlant.limits``) is outside its range,
    NaN included, at the measured ``plant_state`` (angles as measured), the prolongation states of
    the controller ``state`` before the step and the applied ``actuators``; 0 within it. It is the
    C step's ``FD_LIMIT_EXCEEDED`` bit (the sweep kernel evaluates the same ``monitored_function``
    at the true state instead); it never changes a command.

    Examples
    --------
    >>> from flatdesign.simulation.design import load_design
    >>> limit_check_function(load_design("default").controller_config()).size1_out(0)   # no monitored limit
    0
    """
    loop = config.inner
    state = ca.SX.sym("state", config.state_size)
    x = ca.SX.sym("plant_state", len(loop.plant_states))
    act = ca.SX.sym("actuators", len(loop.actuators))
    ranges = loop.monitored_ranges(config.params)
    if ranges is None:
        exceeded = ca.SX(0, 1)
    else:
        value = loop.monitored_function(x, state[config.state_layout["zeta"]], act, ca.DM(list(config.params)))
        inside = (value >= ca.DM(ranges.low)) * (value <= ca.DM(ranges.high))
        exceeded = 1 - inside
    return ca.Function("fd_limit_check", [state, x, act], [exceeded], ["state", "plant_state", "actuators"],
                       ["exceeded"])


def _bounded_contribution(xi, outer, limit):
    """Clamp each outer-loop state so that ``|Cd xi| <= limit`` (a box on ``xi``, exact in C with fmin/fmax)."""
    C = np.asarray(outer.Cd, dtype=float).reshape(-1)
    active = [abs(c) > 0 for c in C]
    share = limit / max(1, sum(active))
    parts = []
    for i, c in enumerate(C):
        if active[i]:
            bound = share / abs(c)
            parts.append(ca.fmin(ca.fmax(xi[i], -bound), bound))
        else:
            parts.append(xi[i])
    return ca.vertcat(*parts)


def command_authority(config: ControllerConfig, ref_jet, directions: int = 8, iterations: int = 40) -> float:
    """The largest change of the command the plant can realize around a reference (the integral limit's default).

    At each sample of ``ref_jet`` (``(N, (r+1) m)``, the reference jet) the
    plant is put on the reference (the feedforward flat maps of the chart of
    the controller's direction) and the command is moved by ``alpha d`` from
    its feedforward value along ``directions`` unit directions ``d``; the
    largest ``alpha`` for which the actuators stay within their limits and
    the prolongation states that carry plant inputs stay within what the
    actuators deliver one sample later is found by bisection. Returns the
    maximum over samples and directions: integrating the outer-loop state
    beyond it can only wind up. Samples where the flat maps are singular are
    skipped; ``inf`` if none is regular.
    """
    loop = config.inner
    m, r = loop.flat_dimension, loop.order
    jet = np.atleast_2d(np.asarray(ref_jet, dtype=float))
    ff = loop.feedforward(jet, np.array(config.params), loop.chart_for_direction(config.direction))
    regular = np.all(np.isfinite(np.hstack([ff["x"], ff["zeta"], ff["act"]])), axis=1)
    if not regular.any():
        return math.inf
    x, zeta, top = ff["x"][regular], ff["zeta"][regular], jet[regular][:, m * r:]
    if m == 1:
        dirs = np.array([[1.0], [-1.0]])
    else:
        angles = np.linspace(0.0, 2 * math.pi, directions, endpoint=False)
        dirs = np.zeros((directions, m))
        dirs[:, 0], dirs[:, 1] = np.cos(angles), np.sin(angles)
    n = x.shape[0] * dirs.shape[0]
    X, Z = np.repeat(x, len(dirs), axis=0), np.repeat(zeta, len(dirs), axis=0)
    V0, Dv = np.repeat(top, len(dirs), axis=0), np.tile(dirs, (x.shape[0], 1))
    params = np.tile(np.array(config.params)[:, None], (1, n))
    carried = [config.carried_ranges.get(s, (-np.inf, np.inf)) for s in loop.prolongation_states]
    carried_low = np.array([c[0] for c in carried])[:, None]
    carried_high = np.array([c[1] for c in carried])[:, None]
    ranges = config.ranges
    feedback, inputs, commands, rates = (f.map(n) for f in (loop.feedback, loop.plant_input_function,
                                                             loop.actuator_commands, loop.prolongation_rates))
    Ts = config.sample_time

    def feasible(alpha):
        with np.errstate(all="ignore"):
            w = feedback(X.T, Z.T, (V0 + alpha[:, None] * Dv).T, params)
            act = np.array(commands(X.T, inputs(Z.T, w), params))
            zeta_next = Z.T + Ts * np.array(rates(X.T, Z.T, w))
        ok = np.all(ranges.within(act.T), axis=1)
        if len(carried):
            # the relative slack covers the rounding of the actuator map at a corner of the box
            slack = 1e-12 * np.maximum(np.abs(carried_low), np.abs(carried_high))
            ok &= np.all((zeta_next >= carried_low - slack) & (zeta_next <= carried_high + slack), axis=0)
        return ok

    lo, hi = np.zeros(n), np.full(n, 1e6)
    feasible0 = feasible(lo)
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        ok = feasible(mid)
        lo, hi = np.where(ok, mid, lo), np.where(ok, hi, mid)
    lo = np.where(feasible0, lo, 0.0)
    return float(lo.max())


class SampledController:
    """Python runtime of the controller: the CasADi step plus its state.

    Any object with ``reset(prolongation)`` and
    ``step(plant_state, ref, disturbance) -> (actuators, flags)`` can stand in
    for it in the simulator (the compiled C controller does).

    Bad input follows the C contract (``FD_BAD_INPUT``): if the step is not
    valid (NaN/Inf anywhere, an overflow, or an implausible jump of the
    measurement, see the module docstring), ``step`` returns zero actuators
    and flags ``[False, False]``, leaves :attr:`state` unchanged except for the
    plausibility counter and sets :attr:`last_valid` to False.

    Parameters
    ----------
    config : ControllerConfig
        The controller; its step function is built once per configuration.
        The state starts at rest (:meth:`ControllerConfig.initial_state`).

    Attributes
    ----------
    state : ndarray
        See :attr:`ControllerConfig.state_layout`.
    last_valid : bool
        False after a step rejected as bad input (``FD_BAD_INPUT`` in C).
    last_command : ndarray
        The command ``v`` of the last step (NaN-free only when valid).

    Examples
    --------
    >>> import numpy as np
    >>> from flatdesign.simulation.design import load_design
    >>> design = load_design("default")
    >>> ctrl = SampledController(design.controller_config())
    >>> ctrl.reset(design.initial.prolongation())
    >>> act, flags = ctrl.step(design.initial.plant_state(), design.reference_vector([0.0])[0])
    >>> act.round(4).tolist(), flags.tolist()          # saturated: the start is 0.28 m off
    ([6.67, -6.369], [True, False])
    >>> ctrl.step(np.array([np.nan, 0.0, 0.0]), design.reference_vector([0.01])[0])[0].tolist(), ctrl.last_valid
    ([0.0, 0.0], False)
    """

    def __init__(self, config: ControllerConfig):
        self.config = config
        self._step = config.step_function
        self.state = config.initial_state()
        self.last_valid = True
        self.last_command = np.full(config.inner.flat_dimension, np.nan)

    def reset(self, prolongation=None) -> None:
        self.state = self.config.initial_state(prolongation)
        self.last_valid = True

    def step(self, plant_state, ref, disturbance=None):
        m = self.config.inner.flat_dimension
        disturbance = np.zeros(m) if disturbance is None else disturbance
        state_next, act, flags, command, valid = self._step(self.state, plant_state, ref, disturbance)
        self.last_valid = float(valid) > 0.5
        self.last_command = np.array(command).reshape(-1)
        state_next = np.array(state_next).reshape(-1)
        if not self.last_valid:
            # Only the plausibility counter moves; not copying the rest keeps it exact (-0.0 too).
            age = self.config.state_layout["age"]
            self.state[age] = state_next[age]
            return np.zeros(self.config.ranges.size), np.zeros(2, dtype=bool)
        self.state = state_next
        return np.array(act).reshape(-1), np.array(flags).reshape(-1)[:2].astype(bool)
