"""The symbolic derivation pipeline: prolongation, static linearizing feedback, flat maps.

Given a :class:`~flatdesign.symbolic.plant.FlatPlant`, :func:`derive`

1. applies the Class I prolongations, giving the prolonged system ``Q``;
2. differentiates each flat-output component along ``Q`` until an input
   appears (its relative degree) and checks that the degrees add up to the
   state dimension, i.e. that ``Q`` is static-feedback linearizable with no
   zero dynamics;
3. solves ``y^(r) = M(x) w + b(x) = a`` for the inputs, giving the linearizing
   feedback ``rho(x, a) = M(x)^-1 (a - b(x))``, so that ``y^(r) = a`` exactly;
4. composes ``rho`` with the inverse of the actuator model (e.g. motor speeds);
5. on every chart (branch of the domain) expresses state, inputs and actuator
   inputs through the flat output and its derivatives (the flat maps);
6. differentiates all of it symbolically (Jacobians).

Everything is SymPy; :mod:`flatdesign.symbolic.casadi_bridge` compiles it for numbers
and C, and :mod:`flatdesign.symbolic.proofs` proves the equivalence conditions.
"""

from __future__ import annotations

import dataclasses
import pickle
from dataclasses import dataclass, field
from functools import cached_property

import sympy as sp

from flatdesign.compile_cache import cached_result
from flatdesign.errors import PlantDescriptionError
from flatdesign.memo import Memo, pickled_state
from flatdesign.symbolic.plant import FlatPlant, jet_symbol
from flatdesign.symbolic.progress import stage


@dataclass(frozen=True)
class ProlongedSystem:
    """The plant after its Class I prolongations: ``x' = f(x, w)``."""

    state: tuple
    inputs: tuple
    dynamics: tuple
    # prolonged state -> the original input it carries (e.g. u -> v)
    carries: dict


@dataclass(frozen=True)
class ChartMaps:
    """Flat maps on one chart: everything as functions of the flat-output jet."""

    name: str
    signs: dict
    jet: tuple                 # flat output and its derivatives, in order
    state: dict                # prolonged state symbol -> expr(jet)
    inputs: dict               # prolonged input symbol -> expr(jet)
    plant_inputs: dict         # original input symbol -> expr(jet)
    actuators: dict            # actuator input symbol -> expr(jet)
    # symbol -> (lo, hi): further open-interval assumptions of the chart (FlatChart.intervals)
    intervals: dict = field(default_factory=dict)

    @property
    def domain(self) -> dict:
        """Every domain assumption as an open interval: signs as ``(0, oo)`` / ``(-oo, 0)``, then intervals."""
        out = {s: ((sp.Integer(0), sp.oo) if sign > 0 else (-sp.oo, sp.Integer(0))) for s, sign in self.signs.items()}
        out.update(self.intervals)
        return out


@dataclass(frozen=True)
class Derivation:
    """Result of :func:`derive`. All fields are SymPy objects."""

    plant: FlatPlant
    prolonged: ProlongedSystem
    relative_degrees: tuple
    flat_coordinates: tuple    # Phi(x): (y_1, y_1', ..., y_2, y_2', ...)
    coordinate_jet: tuple      # the jet symbols Phi maps onto, same order
    command: tuple             # a: the commanded highest derivatives y^(r)
    decoupling_matrix: sp.Matrix
    drift: sp.Matrix
    determinant: sp.Expr
    singular_set: tuple        # factors of det M whose zeros are singular
    feedback: dict             # prolonged input -> expr(x, a)   (rho)
    actuator_inverse: dict     # actuator input -> expr(plant inputs)
    actuator_feedback: dict    # actuator input -> expr(x, a)
    actuated_dynamics: tuple   # the plant's f with inputs written through the actuators (model B)
    charts: tuple              # ChartMaps per branch
    # The plant's held-input flow in actuator inputs (the plant inputs when there is no actuator
    # model), not simplified: simplify would rewrite sinc into a quotient that cancels badly. () without one.
    actuated_flow: tuple = ()

    def __getstate__(self):
        # A pickle of a derivation (also the cache key of its held-flow proof) leaves out what a Memo holds.
        return pickled_state(self)

    @property
    def parameters(self):
        return self.plant.parameters

    @cached_property
    def jacobians(self) -> dict:
        """name -> sp.Matrix: of ``rho`` and the actuator feedback (state, command) and of each chart's maps.

        Computed on first use: simplifying them took a quarter to two thirds of a built-in
        plant's derivation, and a simulation, a sweep or an export needs none of them.
        """
        system, plant = self.prolonged, self.plant
        x, a = sp.Matrix(system.state), sp.Matrix(self.command)
        rho_vec = sp.Matrix([self.feedback[w] for w in system.inputs])
        jac = {"feedback_wrt_state": rho_vec.jacobian(x), "feedback_wrt_command": rho_vec.jacobian(a)}
        if self.actuator_feedback:
            act = sp.Matrix([self.actuator_feedback[k] for k in plant.actuators.inputs])
            # an actuator model that reads the state (a trailer's v1 = v cos(psi)): trigsimp and simplify took
            # about 50 CPU-s for the towed trailer's, for a few per cent fewer operations; one denominator instead
            reads_state = any(e.free_symbols & set(plant.state) for e in plant.actuators.plant_inputs.values())
            tidy = sp.together if reads_state else _simplify
            jac["actuators_wrt_state"] = act.jacobian(x).applyfunc(tidy)
            jac["actuators_wrt_command"] = act.jacobian(a).applyfunc(tidy)
        for chart in self.charts:
            jet = sp.Matrix(chart.jet)
            jac[f"{chart.name}_state_wrt_jet"] = sp.Matrix([chart.state[s] for s in system.state]).jacobian(jet)
            jac[f"{chart.name}_inputs_wrt_jet"] = sp.Matrix([chart.inputs[s] for s in system.inputs]).jacobian(jet)
        return jac


def lie_derivative(expr, state, dynamics):
    """Time derivative of ``expr(x)`` along ``x' = f``."""
    return sp.expand(sum(sp.diff(expr, x) * f for x, f in zip(state, dynamics)))


def prolong(plant: FlatPlant) -> ProlongedSystem:
    """Apply the plant's Class I prolongations in order."""
    state = list(plant.state)
    inputs = list(plant.inputs)
    dynamics = list(plant.dynamics)
    carries = {}
    for pro in plant.prolongations:
        dynamics = [f.subs(pro.input, pro.state) for f in dynamics]
        inputs[inputs.index(pro.input)] = pro.derivative
        state.append(pro.state)
        dynamics.append(pro.derivative)
        carries[pro.state] = pro.input
    return ProlongedSystem(tuple(state), tuple(inputs), tuple(dynamics), carries)


def _relative_degree_chain(component, system: ProlongedSystem):
    chain = [component]
    n = len(system.state)
    while True:
        nxt = lie_derivative(chain[-1], system.state, system.dynamics)
        if nxt.free_symbols & set(system.inputs):
            return chain, nxt
        if len(chain) >= n:
            raise PlantDescriptionError(
                f"flat output component {component}: no input appears in its first {n} derivatives; "
                f"it is not a flat output of the prolonged system")
        chain.append(nxt)


def _singular_factors(det, state):
    numer, _ = sp.fraction(sp.factor(det))  # the denominator never vanishes
    factors = []
    for factor, _ in sp.factor_list(numer)[1]:
        if factor.free_symbols & set(state):
            factors.append(factor)
    return tuple(factors)


def _simplify(expr):
    return sp.simplify(sp.trigsimp(expr))


def divides_by(expr, symbols) -> bool:
    """Whether ``expr`` divides by an expression of ``symbols`` anywhere (a negative power of one).

    Examples
    --------
    >>> v, w, psi = sp.symbols("v w psi")
    >>> divides_by(sp.atan(w * sp.cos(psi) / v), {v}), divides_by(v / sp.cos(psi), {v})
    (True, False)
    """
    wanted = set(symbols)
    return any(isinstance(a, sp.Pow) and a.exp.is_negative and a.base.free_symbols & wanted
               for a in sp.preorder_traversal(sp.sympify(expr)))


def _actuator_flat_map(inverse, plant_inputs, states):
    """An actuator input as a function of the flat output's jet, from the actuator inverse.

    A state-dependent actuator model (a trailer's ``v1 = v cos(psi)``) takes the chart's states too, so
    that no state is left. ``simplify`` of that took minutes for a towed trailer's steering and gave a larger
    expression, so it is only brought over one denominator; the proofs decide the identities either way.
    """
    if not inverse.free_symbols & set(states):
        return sp.simplify(inverse.subs(plant_inputs))
    return sp.together(inverse.subs({**plant_inputs, **states}, simultaneous=True))


def derive(plant: FlatPlant, command_names=None) -> Derivation:
    """Run the whole pipeline on ``plant``.

    Applies the Class I prolongations, finds the relative degree of each
    flat-output component, solves ``M w + b = a`` for the linearizing
    feedback ``rho``, inverts the actuator model and builds the flat maps of
    every chart and the Jacobians.

    Parameters
    ----------
    plant : FlatPlant
        The symbolic plant description.
    command_names : sequence of str, optional
        Names of the commanded highest flat-output derivatives (default
        ``nu_<component>``), e.g. ``a_x, a_y`` for accelerations.

    Returns
    -------
    Derivation
        Prolonged system, relative degrees, flat coordinates, decoupling
        matrix ``M`` and drift ``b``, ``det M`` and its singular factors, the
        feedback ``rho``, the actuator inverse, the maps of each chart and the
        Jacobians; all SymPy objects.

    Raises
    ------
    flatdesign.errors.PlantDescriptionError
        If the prolonged system is not static-feedback linearizable with this
        flat output, or a chart does not cover every state.

    Examples
    --------
    A mass pushed by a force ``F``: the flat output is its position ``p``.

    >>> import sympy as sp
    >>> from flatdesign.symbolic.plant import FlatChart, FlatPlant, jet_symbol
    >>> p, v, F = sp.symbols("p v F", real=True)
    >>> m = sp.Symbol("m", positive=True)
    >>> plant = FlatPlant(name="mass", state=(p, v), inputs=(F,), dynamics=(v, F / m), flat_output=(p,),
    ...                   parameters=(m,), charts=(FlatChart("all", signs={}, state={v: jet_symbol(p, 1)}),))
    >>> D = derive(plant, command_names=("a",))
    >>> D.relative_degrees, D.feedback
    ((2,), {F: a*m})
    """
    stage(f"plant {plant.name}: prolongations and relative degrees")
    system = prolong(plant)
    chains, tops = [], []
    for component in plant.flat_output:
        chain, top = _relative_degree_chain(component, system)
        chains.append(chain)
        tops.append(top)
    degrees = tuple(len(c) for c in chains)
    if sum(degrees) != len(system.state):
        raise PlantDescriptionError(
            f"relative degrees {degrees} of the flat output sum to {sum(degrees)}, but the prolonged "
            f"system has {len(system.state)} states: add or change a prolongation")

    if command_names is None:
        command_names = [f"nu_{c}" for c in plant.flat_output]
    if len(command_names) != len(plant.flat_output):
        raise PlantDescriptionError(
            f"command_names: expected {len(plant.flat_output)} names, got {len(command_names)}")
    command = tuple(sp.Symbol(n, real=True) for n in command_names)

    top = sp.Matrix(tops)
    w = sp.Matrix(system.inputs)
    stage(f"plant {plant.name}: decoupling matrix and the linearizing feedback rho")
    M = top.jacobian(w)
    if any(sp.simplify(sp.diff(e, wi)) != 0 for e in M for wi in system.inputs):
        raise PlantDescriptionError("the flat output's highest derivatives are not affine in the inputs")
    b = top.subs({wi: 0 for wi in system.inputs})
    det = sp.simplify(M.det())
    if det == 0:
        # Not "the output is not flat": a flat output often needs an input transformation or another
        # prolongation first (a speed and a curvature, a thrust prolonged twice).
        rank = M.rank(simplify=True)
        seen = {str(wi) for j, wi in enumerate(system.inputs) if any(e != 0 for e in M[:, j])}
        raise PlantDescriptionError(
            f"decoupling matrix: expected full rank {len(system.inputs)}, got rank {rank} everywhere "
            f"(the highest derivatives {', '.join(f'{c}^({r})' for c, r in zip(plant.flat_output, degrees))} "
            f"depend on the inputs {', '.join(sorted(seen)) or 'none'} only through {rank} combination(s)): "
            f"an input transformation (Actuators) or another prolongation is needed")
    singular = _singular_factors(det, system.state)
    if plant.guard is not None and plant.guard.quantity not in singular:
        raise PlantDescriptionError(
            f"FlatPlant.guard.quantity: det M = {det} vanishes where {', '.join(f'{f} = 0' for f in singular) or 'nowhere'}, "
            f"not where {plant.guard.quantity} = 0; guard one of those factors")
    rho_vec = (M.inv() * (sp.Matrix(command) - b)).applyfunc(_simplify)
    feedback = dict(zip(system.inputs, rho_vec))

    coordinates, coordinate_jet = [], []
    for component, chain in zip(plant.flat_output, chains):
        for k, expr in enumerate(chain):
            coordinates.append(expr)
            coordinate_jet.append(jet_symbol(component, k))

    actuator_inverse, actuator_feedback, actuated = {}, {}, ()
    if plant.actuators is not None:
        stage(f"plant {plant.name}: actuator inverse")
        act = plant.actuators
        actuated = tuple(sp.simplify(f.subs(act.plant_inputs)) for f in plant.dynamics)
        equations = [sp.Eq(u, act.plant_inputs[u]) for u in plant.inputs]
        solutions = sp.solve(equations, list(act.inputs), dict=True)
        if len(solutions) != 1:
            raise PlantDescriptionError(
                f"Actuators: expected one solution for the actuator inputs, got {len(solutions)}")
        actuator_inverse = {k: sp.simplify(v) for k, v in solutions[0].items()}
        allowed = set(plant.inputs) | set(plant.state) | set(plant.parameters)
        for k, v in actuator_inverse.items():
            stray = v.free_symbols - allowed
            if stray:  # e.g. an underdetermined model: an actuator left free
                raise PlantDescriptionError(
                    f"Actuators: expected each actuator input as a function of the plant inputs and states, got "
                    f"{k} = {v}, which depends on {sorted(map(str, stray))}")
        plant_input_values = _plant_inputs_in_prolonged_terms(plant, system, feedback)
        actuator_feedback = {k: _simplify(v.subs(plant_input_values)) for k, v in actuator_inverse.items()}

    stage(f"plant {plant.name}: flat maps of {len(plant.charts)} chart(s)")
    charts = tuple(_chart_maps(plant, system, chart, degrees, feedback, command, actuator_inverse)
                   for chart in plant.charts)

    return Derivation(
        plant=plant, prolonged=system, relative_degrees=degrees,
        flat_coordinates=tuple(coordinates), coordinate_jet=tuple(coordinate_jet),
        command=command, decoupling_matrix=M, drift=b, determinant=det,
        singular_set=singular,
        feedback=feedback, actuator_inverse=actuator_inverse, actuator_feedback=actuator_feedback,
        actuated_dynamics=actuated,
        charts=charts, actuated_flow=_actuated_flow(plant))


def _actuated_flow(plant):
    if plant.held_flow is None:
        return ()
    if plant.actuators is None:
        return plant.held_flow.state
    return tuple(f.subs(plant.actuators.plant_inputs) for f in plant.held_flow.state)


def _plant_inputs_in_prolonged_terms(plant, system, feedback):
    """Original inputs as functions of (prolonged state, command)."""
    values = {}
    for u in plant.inputs:
        carrier = next((s for s, v in system.carries.items() if v == u), None)
        values[u] = carrier if carrier is not None else feedback[u]
    return values


def _chart_maps(plant, system, chart, degrees, feedback, command, actuator_inverse):
    jet = []
    for component, r in zip(plant.flat_output, degrees):
        jet.extend(jet_symbol(component, k) for k in range(r + 1))
    state = {}
    for s in system.state:
        if s in plant.flat_output:
            state[s] = s
        elif s in chart.state:
            state[s] = chart.state[s]
        else:
            raise PlantDescriptionError(f"FlatChart {chart.name!r}: no expression for state {s}")
    top = {c: jet_symbol(c, r) for c, r in zip(plant.flat_output, degrees)}
    command_values = {a: top[c] for a, c in zip(command, plant.flat_output)}
    inputs = {w: sp.simplify(expr.subs(state).subs(command_values)) for w, expr in feedback.items()}
    originals = _plant_inputs_in_prolonged_terms(plant, system, feedback)
    plant_inputs = {u: sp.simplify(sp.sympify(v).subs(state).subs(command_values)) for u, v in originals.items()}
    states = {s: e for s, e in state.items() if s != e}
    actuators = {k: _actuator_flat_map(v, plant_inputs, states) for k, v in actuator_inverse.items()}
    return ChartMaps(chart.name, dict(chart.signs), tuple(jet), state, inputs, plant_inputs, actuators,
                     dict(chart.intervals))


_MODEL_DERIVATIONS = Memo("derivation")


def derive_model(model) -> Derivation:
    """:func:`derive` of a :class:`~flatdesign.symbolic.plant.PlantModel`'s plant, once per live model.

    Every stage takes a model's derivation from here, so the same model is derived once
    (and, through the package's cache of results, once per code version).

    Parameters
    ----------
    model : PlantModel
        The plant, e.g. one of :func:`flatdesign.registry.get`.

    Returns
    -------
    Derivation
        The same object on every call with the same ``model``.

    Examples
    --------
    >>> from flatdesign import registry
    >>> model = registry.get(registry.BUILTIN_PLANTS[0])
    >>> derive_model(model) is derive_model(model)
    True
    """
    return _MODEL_DERIVATIONS.get(model, lambda: _derive_cached(model.plant, model.command_names))


def _derive_cached(plant, command_names) -> Derivation:
    """:func:`derive`, through the package's cache of results: the same plant is derived once per code version."""
    return cached_symbolic("derivation", (plant, command_names), lambda: derive(plant, command_names), Derivation)


def cached_symbolic(name: str, inputs, compute, expected_type):
    """``compute()`` of symbolic ``inputs`` (a plant, a derivation), kept in the package's cache of results.

    For deterministic symbolic work (a derivation, a proof with seeded
    sampling): :func:`flatdesign.compile_cache.cached_result` keyed by the
    pickle of ``inputs``. Inputs holding a class of the user's
    (:func:`_only_known_code`) or that do not pickle are computed every time.

    Parameters
    ----------
    name : str
        The cache entry's stem (``derivation``, ``proof-held-flow``).
    inputs : object
        Everything the result depends on besides the package's code.
    compute : callable
        ``() -> result``.
    expected_type : type
        A cached value of another type is computed again.

    Returns
    -------
    object
        The result of ``compute()``, or the cached one.
    """

    if not _only_known_code(inputs):
        return compute()
    try:
        key = pickle.dumps(inputs, protocol=4)
    except (pickle.PicklingError, TypeError, AttributeError):
        return compute()
    return cached_result(name, key, compute, expected_type)


def _only_known_code(value) -> bool:
    """Whether ``value`` is built only of SymPy's, flatdesign's and Python's own types.

    A pickle names a class, it does not hold its code: a plant with a class of the user's (a SymPy
    ``Function`` subclass with its own derivative, say) could be served a derivation made before the
    class was edited, so such a plant is derived every time.
    """

    def known(obj) -> bool:
        module = type(obj).__module__
        return module is None or module == "builtins" or module.split(".")[0] in ("sympy", "flatdesign", "mpmath")

    stack = [value]
    while stack:
        obj = stack.pop()
        if isinstance(obj, sp.Basic):
            if not all(known(node) for node in sp.preorder_traversal(obj)):
                return False
        elif dataclasses.is_dataclass(obj) and not isinstance(obj, type):
            if not known(obj):
                return False
            stack.extend(getattr(obj, f.name) for f in dataclasses.fields(obj))
        elif isinstance(obj, (tuple, list, set, frozenset)):
            stack.extend(obj)
        elif isinstance(obj, dict):
            stack.extend(obj.keys())
            stack.extend(obj.values())
        elif not known(obj):
            return False
    return True
