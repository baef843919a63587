"""Plant descriptions: the input to the symbolic derivation pipeline.

A :class:`FlatPlant` holds everything the pipeline needs to linearize a flat
plant by prolongation plus static feedback, and nothing numeric:

* the kinematic model ``x' = f(x, u)`` (SymPy symbols and expressions),
* the flat output ``y = h(x)``,
* the Class I prolongations (an input becomes a state, its derivative a new input),
* optionally the actuator model (the inputs as functions of actuator inputs,
  e.g. the unicycle speeds as functions of the wheel speeds),
* the charts that invert the flat coordinates, one per branch of the domain
  (e.g. forward and reverse driving), which the pipeline *proves* correct.

The DDWMR in :mod:`flatdesign.plants.ddwmr` is the first instance; any other plant
that becomes static-feedback linearizable after prolongation plugs in the same
way (the dynamic DDWMR, a car-like robot with two prolongations, ...).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

import sympy as sp

from flatdesign.errors import PlantDescriptionError, PlantTypeError, describe


def _symbols(value, what: str) -> tuple[sp.Symbol, ...]:
    if isinstance(value, sp.Symbol):
        value = (value,)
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
                f"Prolongation: input, state and derivative must be three distinct symbols, "
                f"got {self.input}, {self.state}, {self.derivative}")


@dataclass(frozen=True)
class Actuators:
    """Actuator model: each plant input as a function of the actuator inputs.

    For the DDWMR, ``v = r (w_R + w_L) / 2`` and ``omega = r (w_R - w_L) / d``.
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
                raise PlantDescriptionError(f"Actuators.plant_inputs: keys must be SymPy symbols, got {describe(key)}")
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
    """

    name: str
    signs: Mapping[sp.Symbol, int]
    state: Mapping[sp.Symbol, sp.Expr]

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
                raise PlantDescriptionError(f"FlatChart {self.name!r}.state: keys must be symbols, got {describe(key)}")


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
    state, inputs : sequences of sympy.Symbol
    dynamics : sequence of sympy.Expr
        ``f(x, u)``, one expression per state.
    flat_output : sequence of sympy.Expr
        ``h(x)``: must depend on the state only (no inputs). Each component
        must currently be a state symbol, so that the flat output has a name
        in the jet; that is the case for every mechanical plant we target.
    parameters : sequence of sympy.Symbol
        Physical parameters (e.g. wheel radius), assumed positive.
    prolongations : sequence of Prolongation
        Applied in order; a later one may prolong the input created by an earlier one.
    actuators : Actuators or None
    charts : sequence of FlatChart
        Branches of the inverse flat coordinate map, proved by the pipeline.
    angles : sequence of sympy.Symbol
        States living on the circle: compared through cos and sin in proofs.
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
    notes: tuple = field(default_factory=tuple)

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
        for k, chart in enumerate(self.charts):
            if not isinstance(chart, FlatChart):
                raise PlantTypeError(f"FlatPlant.charts[{k}]: expected a FlatChart, got {describe(chart)}")
            unknown = set(chart.signs) - set(current_states)
            if unknown:
                raise PlantDescriptionError(
                    f"FlatChart {chart.name!r}.signs names {sorted(map(str, unknown))}, which are not states "
                    f"of the prolonged system")
        for angle in self.angles:
            if angle not in state:
                raise PlantDescriptionError(f"FlatPlant.angles: {angle} is not a state")
