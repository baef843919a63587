"""Plant descriptions: the input to the symbolic derivation pipeline.

A :class:`FlatPlant` holds everything the pipeline needs to linearize a flat
plant by prolongation plus static feedback, and nothing numeric:

* the kinematic model ``x' = f(x, u)`` (SymPy symbols and expressions),
* the flat output ``y = h(x)``,
* the Class I prolongations (an input becomes a state, its derivative a new input),
* optionally the actuator model (the inputs as functions of actuator inputs,
  e.g. a unicycle's speed and turn rate as functions of two motor speeds),
* the charts that invert the flat coordinates, one per branch of the domain
  (e.g. forward and reverse driving), which the pipeline *proves* correct;
* the actuator limits and how the controller saturates (what the control
  stage needs), and the singularity guard (which quantity the linearizing
  feedback divides by, and the floor the controller keeps it above).

:class:`PlantModel` wraps a :class:`FlatPlant` with its numeric interface:
the TOML names, units and plausible ranges of its parameters and limits, the
keys that set its initial state, and what it adds to the generic stages, its
typed :class:`~flatdesign.symbolic.extras.PlantExtras`. Each plant of :mod:`flatdesign.plants`
is one such model in one module (or package), found by name through
:mod:`flatdesign.registry`; :func:`flatdesign.symbolic.derivation.derive_model`
derives it once per process.

Each plant of :mod:`flatdesign.plants` is an instance; any other plant
that becomes static-feedback linearizable after prolongation plugs in the same
way (a robot driven by forces, one with two prolongations, ...).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from functools import cached_property

import sympy as sp

from flatdesign.errors import PlantDescriptionError, PlantTypeError, describe
from flatdesign.symbolic.extras import PlantExtras, named_fields_only


def _unordered(value, what: str, kind: str) -> None:
    # A mapping would give its keys and a set an arbitrary order: both silently, where order is meaning.
    if isinstance(value, (Mapping, set, frozenset)):
        raise PlantTypeError(f"{what}: expected an ordered sequence (tuple or list) of {kind}, got {describe(value)}")


def _symbols(value, what: str) -> tuple[sp.Symbol, ...]:
    if isinstance(value, sp.Symbol):
        value = (value,)
    _unordered(value, what, "SymPy symbols")
    try:
        items = tuple(value)
    except TypeError:
        raise PlantTypeError(f"{what}: expected a sequence of SymPy symbols, got {describe(value)}") from None
    if not items:
        raise PlantDescriptionError(f"{what}: expected at least one SymPy symbol, got an empty sequence")
    for item in items:
        if not isinstance(item, sp.Symbol):
            raise PlantDescriptionError(f"{what}: expected SymPy symbols only, got {describe(item)}")
    if len(set(items)) != len(items):
        raise PlantDescriptionError(f"{what}: expected distinct symbols, got duplicates in {items}")
    return items


def _expressions(value, what: str) -> tuple[sp.Expr, ...]:
    if isinstance(value, (sp.Basic, int, float)):
        value = (value,)
    _unordered(value, what, "SymPy expressions")
    try:
        items = tuple(value)
    except TypeError:
        raise PlantTypeError(f"{what}: expected a sequence of SymPy expressions, got {describe(value)}") from None
    out = []
    for item in items:
        if isinstance(item, str):
            # Strings are never sympified: that would execute user text.
            raise PlantTypeError(f"{what}: expected SymPy expressions, got the string {item!r}")
        if isinstance(item, (int, float)):
            item = sp.sympify(item)  # a plain number, not text
        if not isinstance(item, sp.Expr):
            raise PlantTypeError(f"{what}: expected SymPy expressions, got {describe(item)}")
        out.append(item)
    return tuple(out)


@dataclass(frozen=True)
class Prolongation:
    """Class I transformation: input ``input`` becomes state ``state`` with ``state' = derivative``.

    Parameters
    ----------
    input : sympy.Symbol
        The original input that is prolonged (e.g. the speed ``v``).
    state : sympy.Symbol
        The new state that carries its value (e.g. ``u``).
    derivative : sympy.Symbol
        The new input, the time derivative of ``state`` (e.g. ``a_t``).
    """

    input: sp.Symbol
    state: sp.Symbol
    derivative: sp.Symbol

    def __post_init__(self):
        for name in ("input", "state", "derivative"):
            value = getattr(self, name)
            if not isinstance(value, sp.Symbol):
                raise PlantTypeError(f"Prolongation.{name}: expected a SymPy symbol, got {describe(value)}")
        if len({self.input, self.state, self.derivative}) != 3:
            raise PlantDescriptionError(
                f"Prolongation: expected three distinct symbols for input, state and derivative, "
                f"got {self.input}, {self.state}, {self.derivative}")


@dataclass(frozen=True)
class Actuators:
    """Actuator model: each plant input as a function of the actuator inputs.

    For a differential-drive robot, ``v = r (w_R + w_L) / 2`` and ``omega = r (w_R - w_L) / d``.
    The pipeline solves these relations for the actuator inputs itself.
    """

    inputs: tuple[sp.Symbol, ...]
    plant_inputs: Mapping[sp.Symbol, sp.Expr]

    def __post_init__(self):
        object.__setattr__(self, "inputs", _symbols(self.inputs, "Actuators.inputs"))
        if not isinstance(self.plant_inputs, Mapping):
            raise PlantTypeError(
                f"Actuators.plant_inputs: expected a mapping input -> expression, got {describe(self.plant_inputs)}")
        mapping = {}
        for key, expr in self.plant_inputs.items():
            if not isinstance(key, sp.Symbol):
                raise PlantDescriptionError(f"Actuators.plant_inputs: expected SymPy symbols as keys, got {describe(key)}")
            (mapping[key],) = _expressions((expr,), f"Actuators.plant_inputs[{key}]")
        object.__setattr__(self, "plant_inputs", mapping)


@dataclass(frozen=True)
class FlatChart:
    """One branch of the inverse of the flat coordinates.

    Parameters
    ----------
    name : str
        Branch name, e.g. ``"forward"``.
    signs : mapping symbol -> +1 or -1
        The branch's domain: each listed state symbol is strictly positive
        (+1) or strictly negative (-1) on it. Proofs run under exactly these
        assumptions, so a branch covers its whole open domain.
    state : mapping state symbol -> expression of the flat-output jet
        The states that are not themselves flat-output components, as
        functions of the flat output and its derivatives (jet symbols
        ``<name>_d1``, ``<name>_d2``, ... as made by :func:`jet_symbol`).
    intervals : mapping symbol -> (lo, hi), optional
        Further domain assumptions: the symbol (a state of the prolonged
        system or an actuator input) lies in the open interval ``(lo, hi)``,
        e.g. a steering angle in ``(-pi/2, pi/2)``. Bounds are SymPy numbers
        (``-sp.pi / 2``) or ``sp.oo``.
    """

    name: str
    signs: Mapping[sp.Symbol, int]
    state: Mapping[sp.Symbol, sp.Expr]
    intervals: Mapping[sp.Symbol, tuple] = None

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise PlantTypeError(f"FlatChart.name: expected a non-empty string, got {describe(self.name)}")
        for field_name in ("signs", "state"):
            if not isinstance(getattr(self, field_name), Mapping):
                raise PlantTypeError(f"FlatChart {self.name!r}.{field_name}: expected a mapping, "
                                     f"got {describe(getattr(self, field_name))}")
        state = {}
        for key, expr in self.state.items():
            (state[key],) = _expressions((expr,), f"FlatChart {self.name!r}.state[{key}]")
        object.__setattr__(self, "state", state)
        for key, sign in self.signs.items():
            if not isinstance(key, sp.Symbol) or sign not in (1, -1):
                raise PlantDescriptionError(
                    f"FlatChart {self.name!r}.signs: expected symbol -> +1 or -1, got {key!r} -> {sign!r}")
        for key in self.state:
            if not isinstance(key, sp.Symbol):
                raise PlantDescriptionError(f"FlatChart {self.name!r}.state: expected symbols as keys, got {describe(key)}")
        intervals = {} if self.intervals is None else self.intervals
        if not isinstance(intervals, Mapping):
            raise PlantTypeError(f"FlatChart {self.name!r}.intervals: expected a mapping symbol -> (lo, hi), "
                                 f"got {describe(intervals)}")
        checked = {}
        for key, bounds in intervals.items():
            if not isinstance(key, sp.Symbol):
                raise PlantDescriptionError(f"FlatChart {self.name!r}.intervals: expected symbols as keys, got {describe(key)}")
            try:
                lo, hi = (sp.sympify(b) if isinstance(b, (int, float)) else b for b in bounds)
            except (TypeError, ValueError):
                raise PlantDescriptionError(f"FlatChart {self.name!r}.intervals[{key}]: expected (lo, hi), "
                                            f"got {describe(bounds)}") from None
            if not (isinstance(lo, sp.Expr) and isinstance(hi, sp.Expr) and lo.is_number and hi.is_number
                    and lo.is_extended_real and hi.is_extended_real and bool(lo < hi)):
                raise PlantDescriptionError(f"FlatChart {self.name!r}.intervals[{key}]: expected numbers lo < hi, "
                                            f"got {describe(bounds)}")
            if key in self.signs:
                # Two domain statements for one symbol: one of them is redundant or they contradict.
                raise PlantDescriptionError(f"FlatChart {self.name!r}: {key} has both a sign and an interval; "
                                            f"give one (a sign is the interval (0, oo) or (-oo, 0))")
            checked[key] = (lo, hi)
        object.__setattr__(self, "intervals", checked)

    @property
    def domain(self) -> dict:
        """Every domain assumption as an open interval: ``signs`` as ``(0, oo)`` / ``(-oo, 0)``, then ``intervals``."""
        out = {s: ((sp.Integer(0), sp.oo) if sign > 0 else (-sp.oo, sp.Integer(0))) for s, sign in self.signs.items()}
        out.update(self.intervals)
        return out


SATURATION_RULES = ("scale", "clip")


@dataclass(frozen=True)
class SingularityGuard:
    """Where the linearizing feedback is singular, and how the controller keeps away from it.

    Parameters
    ----------
    quantity : sympy.Symbol
        A state of the prolonged system that ``det M`` vanishes with (the
        speed ``u`` of a wheeled robot): the controller evaluates ``rho`` at
        ``sign(q) max(|q|, floor)`` instead of ``q``.
    floor : float
        Default floor of ``|q|`` in the quantity's unit (a design may set its own).
    unit : str
        Unit of ``quantity`` and ``floor``, for messages and docs.
    """

    quantity: sp.Symbol
    floor: float
    unit: str = ""

    def __post_init__(self):
        if not isinstance(self.quantity, sp.Symbol):
            raise PlantTypeError(f"SingularityGuard.quantity: expected a SymPy symbol, got {describe(self.quantity)}")
        if isinstance(self.floor, bool) or not isinstance(self.floor, (int, float)) \
                or not (math.isfinite(self.floor) and self.floor > 0):
            raise PlantDescriptionError(f"SingularityGuard.floor: expected a positive finite number, "
                                        f"got {describe(self.floor)}")
        object.__setattr__(self, "floor", float(self.floor))


@dataclass(frozen=True)
class HeldInputFlow:
    """The exact flow of ``x' = f(x, u)`` over a time ``step`` with the inputs ``u`` held.

    ``state[i]`` is ``x_i(step)`` as an expression of the initial state, the
    (held) plant inputs, the parameters and ``step``. The simulator steps the
    plant with it instead of RK4 substeps (a zero-order hold is exact for it),
    and :func:`flatdesign.symbolic.proofs.held_input_flow` proves it: it
    starts at the state (``step = 0``) and its derivative in ``step`` is the
    dynamics at the flow. Write removable singularities with
    :class:`sympy.sinc` (``sin(a)/a``, 1 at 0), which the CasADi bridge
    evaluates without dividing by zero, rather than as a quotient that
    cancels badly for small turn rates.

    Parameters
    ----------
    step : sympy.Symbol
        The held interval's length (s); not a state, input or parameter.
    state : sequence of sympy.Expr
        One expression per state of :attr:`FlatPlant.state`, in that order.
    """

    step: sp.Symbol
    state: tuple

    def __post_init__(self):
        if not isinstance(self.step, sp.Symbol):
            raise PlantTypeError(f"HeldInputFlow.step: expected a SymPy symbol, got {describe(self.step)}")
        state = _expressions(self.state, "HeldInputFlow.state")
        for i, expr in enumerate(state):
            if expr.has(sp.nan, sp.zoo, sp.oo, -sp.oo):
                raise PlantDescriptionError(f"HeldInputFlow.state[{i}]: expected a finite expression, got {expr}")
        object.__setattr__(self, "state", state)


def planar_arc_flow(position: tuple, heading: sp.Symbol, speed, turn_rate, step: sp.Symbol) -> tuple:
    """The flow of planar kinematics ``p' = speed (cos heading, sin heading)``, ``heading' = turn_rate``.

    With ``speed`` and ``turn_rate`` held the path is a circular arc (a
    straight line at zero turn rate): over ``step`` the heading turns by
    ``a = turn_rate step`` and the position moves by the chord
    ``speed step sinc(a / 2)`` along the mean heading ``heading + a / 2``.
    That form is exact and keeps its full precision at small turn rates.

    Parameters
    ----------
    position : (sympy.Symbol, sympy.Symbol)
        The position states ``(p_x, p_y)`` (m).
    heading : sympy.Symbol
        The heading state (rad).
    speed, turn_rate : sympy.Expr
        The held speed (m/s) and turn rate (rad/s), in plant inputs and parameters.
    step : sympy.Symbol
        The held interval's length (s).

    Returns
    -------
    tuple of sympy.Expr
        ``(p_x(step), p_y(step), heading(step))``.

    Examples
    --------
    >>> import sympy as sp
    >>> x, y, th, v, w, h = sp.symbols("x y theta v omega h", real=True)
    >>> planar_arc_flow((x, y), th, v, w, h)[2]
    h*omega + theta
    """
    half = turn_rate * step / 2
    chord = speed * step * sp.sinc(half)
    return (position[0] + chord * sp.cos(heading + half), position[1] + chord * sp.sin(heading + half),
            heading + turn_rate * step)


def jet_symbol(flat_component: sp.Symbol, order: int) -> sp.Symbol:
    """Symbol for the ``order``-th time derivative of a flat-output component.

    Order 0 is the component itself; higher orders are named ``<name>_d<k>``.
    """
    if order == 0:
        return flat_component
    return sp.Symbol(f"{flat_component.name}_d{order}", real=True)


@dataclass(frozen=True)
class FlatPlant:
    """A symbolic plant description for the derivation pipeline.

    Parameters
    ----------
    name : str
        A non-empty name, shown in messages and by ``flatdesign derive``.
    state, inputs : sequences of sympy.Symbol
        The state ``x`` and the inputs ``u`` of ``x' = f(x, u)``.
    dynamics : sequence of sympy.Expr
        ``f(x, u)``, one expression per state.
    flat_output : sequence of sympy.Expr
        ``h(x)``: must depend on the state only (no inputs). Each component
        must currently be a state symbol, so that the flat output has a name
        in the jet; that is the case for every mechanical plant we target.
    parameters : sequence of sympy.Symbol
        Physical parameters (e.g. a radius or a mass), assumed positive.
    prolongations : sequence of Prolongation
        Applied in order; a later one may prolong the input created by an earlier one.
    actuators : Actuators or None
        The plant inputs as functions of the actuator inputs (e.g. motor
        speeds); None when the inputs are the actuators.
    charts : sequence of FlatChart
        Branches of the inverse flat coordinate map, proved by the pipeline.
    angles : sequence of sympy.Symbol
        States living on the circle: compared through cos and sin in proofs.
    actuator_limits : mapping symbol -> expression or (low, high), optional
        The range of each actuator input (the inputs of ``actuators``, or
        the plant inputs when there is no actuator model). A single
        expression ``limit`` means ``|actuator| <= limit`` (a positive
        expression in ``parameters``, e.g. the symbol ``w_max``); a pair
        ``(low, high)`` means ``low <= actuator <= high``, for example a
        rotor thrust ``(0, T_max)`` or a speed that reverses slower than it
        goes forward, ``(-v_rev, v_max)``. Each bound is a number or an expression
        in ``parameters``, with ``low < high`` provably; with the ``"scale"``
        rule the range must also hold zero (``low <= 0 <= high``), since that
        rule brings the commands towards zero.
        The controller, the simulator and the minimum-time bound need them;
        the derivation and the proofs do not. :attr:`actuator_ranges` gives
        every limit as its pair.
    saturation : {"scale", "clip"}
        How the controller keeps the actuators within their limits:
        ``"scale"`` multiplies the whole actuator vector by one factor (for
        a differential drive it keeps the curvature), ``"clip"`` clips each actuator on
        its own.
    guard : SingularityGuard or None
        The quantity the linearizing feedback divides by (a factor of
        ``det M``) and the floor the controller keeps its magnitude above.
    held_flow : HeldInputFlow or None
        The exact solution of the dynamics with the inputs held over a
        sample, when there is a closed form (kinematic plants: an arc). The
        simulator, the sweep kernel and the exported example step the plant
        with it; without it they take RK4 substeps.
    limits : mapping expression -> limit or (low, high), optional
        *Monitored* limits: any expression of the states (prolongation
        states included), plant inputs, actuator inputs and parameters that
        must stay within its range, for example a pitch ``theta: (-0.5,
        0.5)``, a hitch angle or a speed. They are not saturated (nothing
        can act on a state directly); every stage checks and reports them
        (:attr:`monitored_limits`). The bounds are written as for
        ``actuator_limits``.
    """

    name: str
    state: tuple
    inputs: tuple
    dynamics: tuple
    flat_output: tuple
    parameters: tuple = ()
    prolongations: tuple = ()
    actuators: Actuators | None = None
    charts: tuple = ()
    angles: tuple = ()
    actuator_limits: Mapping = None
    saturation: str = "scale"
    guard: SingularityGuard | None = None
    held_flow: HeldInputFlow | None = None
    limits: Mapping = None

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise PlantTypeError(f"FlatPlant.name: expected a non-empty string, got {describe(self.name)}")
        state = _symbols(self.state, "FlatPlant.state")
        inputs = _symbols(self.inputs, "FlatPlant.inputs")
        dynamics = _expressions(self.dynamics, "FlatPlant.dynamics")
        flat = _expressions(self.flat_output, "FlatPlant.flat_output")
        params = _symbols(self.parameters, "FlatPlant.parameters") if self.parameters else ()
        object.__setattr__(self, "state", state)
        object.__setattr__(self, "inputs", inputs)
        object.__setattr__(self, "dynamics", dynamics)
        object.__setattr__(self, "flat_output", flat)
        object.__setattr__(self, "parameters", params)
        object.__setattr__(self, "prolongations", tuple(self.prolongations))
        object.__setattr__(self, "charts", tuple(self.charts))
        object.__setattr__(self, "angles", tuple(self.angles))

        if set(state) & set(inputs):
            raise PlantDescriptionError(
                f"FlatPlant.state and FlatPlant.inputs share symbols {sorted(map(str, set(state) & set(inputs)))}")
        if len(dynamics) != len(state):
            raise PlantDescriptionError(
                f"FlatPlant.dynamics: expected {len(state)} expressions (one per state), got {len(dynamics)}")
        allowed = set(state) | set(inputs) | set(params)
        for i, expr in enumerate(dynamics):
            stray = expr.free_symbols - allowed
            if stray:
                raise PlantDescriptionError(
                    f"FlatPlant.dynamics[{i}] uses {sorted(map(str, stray))}, which are neither states, "
                    f"inputs nor parameters")
        if not flat:
            raise PlantDescriptionError("FlatPlant.flat_output: expected at least one component, got none")
        if len(flat) != len(inputs):
            raise PlantDescriptionError(
                f"FlatPlant.flat_output: a flat output has as many components as inputs "
                f"({len(inputs)}), got {len(flat)}")
        for i, expr in enumerate(flat):
            if expr.free_symbols & set(inputs):
                raise PlantDescriptionError(
                    f"FlatPlant.flat_output[{i}] = {expr} depends on inputs; expected a function of the state only")
            if not expr.free_symbols & set(state):
                raise PlantDescriptionError(
                    f"FlatPlant.flat_output[{i}] = {expr} is not a function of the state {state}")
            if expr.free_symbols - set(state) - set(params):
                raise PlantDescriptionError(
                    f"FlatPlant.flat_output[{i}] = {expr} uses unknown symbols "
                    f"{sorted(map(str, expr.free_symbols - set(state) - set(params)))}")
            if not isinstance(expr, sp.Symbol):
                raise PlantDescriptionError(
                    f"FlatPlant.flat_output[{i}] = {expr}: expected a state symbol (a flat output that is "
                    f"a state component); introduce it as a state by a change of coordinates first")
        current_inputs = list(inputs)
        current_states = list(state)
        for k, pro in enumerate(self.prolongations):
            if not isinstance(pro, Prolongation):
                raise PlantTypeError(f"FlatPlant.prolongations[{k}]: expected a Prolongation, got {describe(pro)}")
            if pro.input not in current_inputs:
                raise PlantDescriptionError(
                    f"FlatPlant.prolongations[{k}]: {pro.input} is not an input at that stage "
                    f"(inputs are {current_inputs})")
            if pro.state in current_states or pro.state in current_inputs or pro.derivative in current_states:
                raise PlantDescriptionError(
                    f"FlatPlant.prolongations[{k}]: new symbols {pro.state}, {pro.derivative} clash with existing ones")
            current_inputs[current_inputs.index(pro.input)] = pro.derivative
            current_states.append(pro.state)
        if self.actuators is not None:
            if not isinstance(self.actuators, Actuators):
                raise PlantTypeError(f"FlatPlant.actuators: expected Actuators, got {describe(self.actuators)}")
            if set(self.actuators.plant_inputs) != set(inputs):
                raise PlantDescriptionError(
                    f"FlatPlant.actuators.plant_inputs: expected one expression for each input {inputs}, "
                    f"got keys {tuple(self.actuators.plant_inputs)}")
            # the plant state may enter (a trailer's v1 = v cos(psi)); the prolongation states may not: the
            # actuators drive the plant itself
            allowed = {*self.actuators.inputs, *state, *params}
            for key, expr in self.actuators.plant_inputs.items():
                stray = expr.free_symbols - allowed
                if stray:
                    raise PlantDescriptionError(
                        f"FlatPlant.actuators.plant_inputs[{key}] = {expr} uses {sorted(map(str, stray))}, which "
                        f"are neither actuator inputs, plant states nor parameters")
                if not expr.free_symbols & set(self.actuators.inputs):
                    raise PlantDescriptionError(
                        f"FlatPlant.actuators.plant_inputs[{key}] = {expr}: expected an expression of the actuator "
                        f"inputs {self.actuators.inputs}")
        for k, chart in enumerate(self.charts):
            if not isinstance(chart, FlatChart):
                raise PlantTypeError(f"FlatPlant.charts[{k}]: expected a FlatChart, got {describe(chart)}")
            unknown = set(chart.signs) - set(current_states)
            if unknown:
                raise PlantDescriptionError(
                    f"FlatChart {chart.name!r}.signs names {sorted(map(str, unknown))}, which are not states "
                    f"of the prolonged system")
            act = self.actuators.inputs if self.actuators is not None else inputs
            unknown = set(chart.intervals) - set(current_states) - set(act)
            if unknown:
                raise PlantDescriptionError(
                    f"FlatChart {chart.name!r}.intervals names {sorted(map(str, unknown))}, which are neither "
                    f"states of the prolonged system nor actuator inputs")
        for angle in self.angles:
            if angle not in state:
                raise PlantDescriptionError(f"FlatPlant.angles: {angle} is not a state")
        actuator_inputs = self.actuators.inputs if self.actuators is not None else inputs
        limits = {} if self.actuator_limits is None else self.actuator_limits
        if not isinstance(limits, Mapping):
            raise PlantTypeError(f"FlatPlant.actuator_limits: expected a mapping actuator -> limit, "
                                 f"got {describe(limits)}")
        checked, ranges = {}, {}
        for key, value in limits.items():
            if key not in actuator_inputs:
                raise PlantDescriptionError(f"FlatPlant.actuator_limits: {key} is not an actuator input "
                                            f"(actuator inputs are {actuator_inputs})")
            checked[key], ranges[key] = _actuator_range(key, value, params, self.saturation)
        if checked and set(checked) != set(actuator_inputs):
            raise PlantDescriptionError(f"FlatPlant.actuator_limits: expected a limit for every actuator input "
                                        f"{actuator_inputs}, got {tuple(checked)}")
        object.__setattr__(self, "actuator_limits", checked)
        object.__setattr__(self, "_ranges", ranges)
        if self.saturation not in SATURATION_RULES:
            raise PlantDescriptionError(f"FlatPlant.saturation: expected one of {SATURATION_RULES}, "
                                        f"got {describe(self.saturation)}")
        if self.guard is not None:
            if not isinstance(self.guard, SingularityGuard):
                raise PlantTypeError(f"FlatPlant.guard: expected a SingularityGuard, got {describe(self.guard)}")
            if self.guard.quantity not in current_states:
                raise PlantDescriptionError(f"FlatPlant.guard.quantity: {self.guard.quantity} is not a state of "
                                            f"the prolonged system {tuple(current_states)}")
        if self.held_flow is not None:
            self._check_held_flow(state, inputs, params)
        self._check_monitored_limits(current_states, inputs, actuator_inputs, params)

    def _check_monitored_limits(self, states, inputs, actuator_inputs, params):
        limits = {} if self.limits is None else self.limits
        if not isinstance(limits, Mapping):
            raise PlantTypeError(f"FlatPlant.limits: expected a mapping expression -> limit or (low, high), "
                                 f"got {describe(limits)}")
        allowed = {*states, *inputs, *actuator_inputs, *params}
        monitored = []
        for key, value in limits.items():
            (expr,) = _expressions((key,), "FlatPlant.limits")
            stray = expr.free_symbols - allowed
            if stray:
                raise PlantDescriptionError(
                    f"FlatPlant.limits[{expr}] uses {sorted(map(str, stray))}, which are neither states, inputs, "
                    f"actuator inputs nor parameters")
            if not expr.free_symbols - set(params):
                raise PlantDescriptionError(f"FlatPlant.limits[{expr}]: expected an expression of the states, "
                                            f"inputs or actuator inputs, got one of the parameters only")
            _, (low, high) = _bounds(f"FlatPlant.limits[{expr}]", value, params)
            monitored.append(MonitoredLimit(str(expr), expr, low, high))
        names = [m.name for m in monitored]
        if len(set(names)) != len(names):
            raise PlantDescriptionError(f"FlatPlant.limits: expected each expression once, got {names}")
        object.__setattr__(self, "limits", {m.expression: value for m, value in zip(monitored, limits.values())})
        object.__setattr__(self, "_monitored", tuple(monitored))

    def _check_held_flow(self, state, inputs, params):
        flow = self.held_flow
        if not isinstance(flow, HeldInputFlow):
            raise PlantTypeError(f"FlatPlant.held_flow: expected a HeldInputFlow, got {describe(flow)}")
        # Not an actuator input either: the simulator writes the plant inputs through the actuators into the flow.
        taken = {*state, *inputs, *params, *self.actuator_inputs,
                 *(s for p in self.prolongations for s in (p.state, p.derivative))}
        if flow.step in taken:
            raise PlantDescriptionError(f"FlatPlant.held_flow.step: {flow.step} is already a state, input, actuator "
                                        f"input, prolongation symbol or parameter; expected a symbol of its own")
        if len(flow.state) != len(state):
            raise PlantDescriptionError(f"FlatPlant.held_flow.state: expected {len(state)} expressions (one per "
                                        f"state), got {len(flow.state)}")
        allowed = set(state) | set(inputs) | set(params) | {flow.step}
        for i, expr in enumerate(flow.state):
            stray = expr.free_symbols - allowed
            if stray:
                raise PlantDescriptionError(
                    f"FlatPlant.held_flow.state[{i}] uses {sorted(map(str, stray))}, which are neither states, "
                    f"inputs, parameters nor the step {flow.step}")

    @property
    def actuator_inputs(self) -> tuple:
        """The actuator inputs: those of ``actuators``, or the plant inputs when there is no actuator model."""
        return self.actuators.inputs if self.actuators is not None else self.inputs

    @property
    def actuator_ranges(self) -> dict:
        """Actuator input -> ``(low, high)`` (SymPy), ``low <= actuator <= high``; ``limit`` is ``(-limit, limit)``."""
        return dict(self._ranges)

    @property
    def monitored_limits(self) -> tuple:
        """The :class:`MonitoredLimit` of each entry of ``limits``, in their order."""
        return self._monitored

    @property
    def symmetric_limits(self) -> bool:
        """True when every actuator limit is a ``|actuator| <= limit`` (the C API's ``FD_ACTUATOR_LIMITS``)."""
        return all(not isinstance(v, tuple) for v in self.actuator_limits.values())


@dataclass(frozen=True)
class MonitoredLimit:
    """A monitored limit ``low <= expression <= high`` (``FlatPlant.limits``); ``name`` is the expression's text."""

    name: str
    expression: sp.Expr
    low: sp.Expr
    high: sp.Expr


def _actuator_range(key, value, params, saturation) -> tuple:
    """One entry of ``FlatPlant.actuator_limits``: ``(as stored, (low, high))``, or a one-line refusal."""
    where = f"FlatPlant.actuator_limits[{key}]"
    stored, (low, high) = _bounds(where, value, params)
    # The scale rule multiplies every command by one factor in [0, 1]: it can only reach a range holding zero.
    if isinstance(stored, tuple) and saturation == "scale" and not (
            low.is_nonpositive is True and high.is_nonnegative is True):
        raise PlantDescriptionError(f"{where}: the saturation rule 'scale' brings the commands towards zero, so "
                                    f"it needs low <= 0 <= high, got ({low}, {high}); use saturation='clip'")
    return stored, (low, high)


def _bounds(where, value, params) -> tuple:
    """A limit ``L`` (``|q| <= L``) or a pair ``(low, high)``: ``(as stored, (low, high))``, or a one-line refusal."""
    if isinstance(value, (tuple, list)):
        if len(value) != 2:
            raise PlantDescriptionError(f"{where}: expected a limit or a pair (low, high), got {len(value)} values")
        low, high = _expressions(tuple(value), where)
        stored = (low, high)
    else:
        (limit,) = _expressions((value,), where)
        low, high, stored = -limit, limit, None
    for bound in (low, high):
        stray = bound.free_symbols - set(params)
        if stray:
            raise PlantDescriptionError(f"{where} = {value} uses {sorted(map(str, stray))}, which are not parameters")
        if bound.is_finite is not True:
            raise PlantDescriptionError(f"{where}: expected finite bounds, got {bound}")
    if stored is None:
        if high.is_positive is not True:
            # Parameters are positive symbols, so a valid limit is provably positive.
            raise PlantDescriptionError(f"{where}: expected a positive expression of the parameters, got {high}")
        return high, (low, high)
    if (high - low).is_positive is not True:
        raise PlantDescriptionError(f"{where}: expected (low, high) with low < high for every positive "
                                    f"parameter, got ({low}, {high})")
    return stored, (low, high)


# --------------------------------------------------------------------------- numeric interface

PARAMETER_KINDS = ("physical", "limit")


@dataclass(frozen=True)
class PlantParameter:
    """One numeric parameter of a plant as design files name it.

    Parameters
    ----------
    key : str
        TOML key in the design's ``[plant]`` table, e.g. ``"mass"``.
    symbol : sympy.Symbol
        The parameter in :attr:`FlatPlant.parameters`.
    unit : str
        SI unit, e.g. ``"m"``.
    plausible : (float, float)
        Inclusive range of physically meaningful values; a design outside it
        is rejected with ``reason``.
    reason : str
        Why the range is what it is (shown in the error).
    kind : {"physical", "limit"}
        ``"physical"`` parameters may differ between controller and plant
        (sweeps draw their mismatch); ``"limit"`` parameters are actuator limits.
    """

    key: str
    symbol: sp.Symbol
    unit: str
    plausible: tuple
    reason: str
    kind: str = "physical"

    def __post_init__(self):
        if not isinstance(self.key, str) or not self.key.isidentifier():
            raise PlantTypeError(f"PlantParameter.key: expected an identifier, got {describe(self.key)}")
        if not isinstance(self.symbol, sp.Symbol):
            raise PlantTypeError(f"PlantParameter {self.key}.symbol: expected a SymPy symbol, got {describe(self.symbol)}")
        lo, hi = self.plausible
        if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
            raise PlantDescriptionError(f"PlantParameter {self.key}.plausible: expected 0 < lo < hi, got {self.plausible}")
        if self.kind not in PARAMETER_KINDS:
            raise PlantDescriptionError(f"PlantParameter {self.key}.kind: expected one of {PARAMETER_KINDS}, "
                                        f"got {describe(self.kind)}")
        object.__setattr__(self, "plausible", (float(lo), float(hi)))


@dataclass(frozen=True)
class InitialValue:
    """A key of the design's ``[initial]`` table and the prolonged-system states it sets.

    Parameters
    ----------
    key : str
        TOML key, e.g. ``"position"`` or ``"speed"``.
    symbols : sequence of sympy.Symbol
        States of the prolonged system (plant states or prolongation states), in order.
    unit : str
        Units, e.g. ``"m, m, rad"``.
    required : bool
        A design must give it; otherwise the states start at 0.
    """

    key: str
    symbols: tuple
    unit: str
    required: bool = False

    def __post_init__(self):
        if not isinstance(self.key, str) or not self.key.isidentifier():
            raise PlantTypeError(f"InitialValue.key: expected an identifier, got {describe(self.key)}")
        object.__setattr__(self, "symbols", _symbols(self.symbols, f"InitialValue {self.key}.symbols"))


@named_fields_only
@dataclass(frozen=True, eq=False)
class PlantModel:
    """A plant as the whole pipeline uses it: its :class:`FlatPlant` plus the numeric interface.

    Parameters
    ----------
    name : str
        Name in design files (``[plant] model = "..."``) and on the CLI.
    description : str
        One line for listings and reports.
    flat_plant : callable
        ``() -> FlatPlant``; called once per process (:attr:`plant`).
    parameters : sequence of PlantParameter
        One per symbol of ``FlatPlant.parameters``, physical ones and limits.
    initial : sequence of InitialValue
        The keys of the ``[initial]`` table.
    command_names : sequence of str, optional
        Names of the commanded highest flat-output derivatives (``a_x, a_y``).
    extras : PlantExtras, optional
        The plant's typed extensions of the generic stages (its checks against
        a publication, its own C API, its speed bound, its analytic minimum
        time, older design-file tables): :class:`~flatdesign.symbolic.extras.PlantExtras`;
        default none.
    """

    name: str
    description: str
    flat_plant: Callable
    parameters: tuple
    initial: tuple
    command_names: tuple | None = None
    extras: PlantExtras = field(default_factory=PlantExtras)

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name.isidentifier():
            raise PlantTypeError(f"PlantModel.name: expected an identifier, got {describe(self.name)}")
        if not callable(self.flat_plant):
            raise PlantTypeError(f"PlantModel.flat_plant: expected a callable returning a FlatPlant, "
                                 f"got {describe(self.flat_plant)}")
        params = tuple(self.parameters)
        for item in params:
            if not isinstance(item, PlantParameter):
                raise PlantTypeError(f"PlantModel {self.name}.parameters: expected PlantParameter items, "
                                     f"got {describe(item)}")
        initial = tuple(self.initial)
        for item in initial:
            if not isinstance(item, InitialValue):
                raise PlantTypeError(f"PlantModel {self.name}.initial: expected InitialValue items, got {describe(item)}")
        object.__setattr__(self, "parameters", params)
        object.__setattr__(self, "initial", initial)
        if not isinstance(self.extras, PlantExtras):
            raise PlantTypeError(f"PlantModel {self.name}.extras: expected a PlantExtras, got {describe(self.extras)}")
        keys = {p.key for p in params}
        for table, claimed in (self.extras.legacy_tables or {}).items():
            stray = [key for key in claimed if key not in keys]
            if stray:
                raise PlantDescriptionError(f"PlantModel {self.name}.extras.legacy_tables[{table!r}]: expected keys of "
                                            f"its parameters ({', '.join(sorted(keys))}), got {', '.join(stray)}")
        if self.command_names is not None:
            object.__setattr__(self, "command_names", tuple(self.command_names))

    @cached_property
    def plant(self) -> FlatPlant:
        """The symbolic description (built once), checked against the numeric interface."""
        plant = self.flat_plant()
        if not isinstance(plant, FlatPlant):
            raise PlantTypeError(f"PlantModel {self.name}.flat_plant(): expected a FlatPlant, got {describe(plant)}")
        declared = [p.symbol for p in self.parameters]
        if set(declared) != set(plant.parameters) or len(declared) != len(plant.parameters):
            raise PlantDescriptionError(
                f"PlantModel {self.name}.parameters: expected one PlantParameter per FlatPlant parameter "
                f"{tuple(map(str, plant.parameters))}, got {tuple(map(str, declared))}")
        states = set(plant.state) | {pro.state for pro in plant.prolongations}
        for item in self.initial:
            stray = set(item.symbols) - states
            if stray:
                raise PlantDescriptionError(f"PlantModel {self.name}.initial[{item.key!r}]: "
                                            f"{sorted(map(str, stray))} are not states of the prolonged system")
        return plant

    @property
    def parameter_keys(self) -> tuple:
        """TOML keys of the parameters, in the order of :attr:`FlatPlant.parameters`."""
        order = {p.symbol: p for p in self.parameters}
        return tuple(order[s].key for s in self.plant.parameters)

    def actuator_units(self, actuators=None) -> tuple:
        """The unit of each actuator input (of ``actuators``, default :attr:`FlatPlant.actuator_inputs`).

        That of the parameter bounding it: its limit, or the upper (else the
        negated lower) bound of its range, when that is one parameter; empty
        otherwise.
        """
        ranges = self.plant.actuator_ranges
        return tuple(self._unit_of_range(*ranges.get(a, (None, None)))
                     for a in (self.plant.actuator_inputs if actuators is None else actuators))

    def monitored_units(self) -> tuple:
        """The unit of each monitored limit (``FlatPlant.limits``), by the rule of :meth:`actuator_units`.

        A limit on an angle state with numbers for bounds (a hitch angle within ``+-pi/2``) is in rad.
        """
        angles = set(self.plant.angles)
        return tuple(self._unit_of_range(m.low, m.high) or ("rad" if m.expression in angles else "")
                     for m in self.plant.monitored_limits)

    def _unit_of_range(self, low, high) -> str:
        by_symbol = {p.symbol: p.unit for p in self.parameters}
        return by_symbol.get(high, "") or by_symbol.get(None if low is None else -low, "")

    def parameter(self, key: str) -> PlantParameter:
        """The :class:`PlantParameter` with TOML key ``key``."""
        for p in self.parameters:
            if p.key == key:
                return p
        raise PlantDescriptionError(f"plant {self.name}: no parameter {key!r} "
                                    f"(parameters: {', '.join(p.key for p in self.parameters)})")
