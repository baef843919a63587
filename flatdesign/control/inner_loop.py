"""The inner loop of any flat plant as named CasADi functions, compiled from its derivation.

The inner loop is the nonlinear half of the two-loop controller (article,
Figs. 8-11): the prolongation states ``zeta`` (for a wheeled robot the speed ``u``,
``u' = a_t``) and the static feedback ``rho`` that maps the commanded highest
flat-output derivatives ``v = y^(r)`` to the inputs of the prolonged system,
then to the plant inputs and to the actuators.

:class:`InnerLoop` builds, once per plant model, every function the numeric
stages need, each by :mod:`flatdesign.symbolic.casadi_bridge` from the SymPy
expressions of the derivation (none is written by hand). Vectors are ordered
as the plant description orders them:

``x``
    the plant state (what the controller measures), ``FlatPlant.state``;
``zeta``
    the prolongation states, in the order of ``FlatPlant.prolongations``;
``params``
    ``FlatPlant.parameters`` (physical parameters and actuator limits);
``w``
    the inputs of the prolonged system, ``Derivation.prolonged.inputs``;
``u``
    the plant inputs, ``FlatPlant.inputs``;
``act``
    the actuator inputs, ``FlatPlant.actuator_inputs`` (the plant inputs
    when the plant has no actuator model);
``y_jet``
    flat-output derivatives, derivative-major: entry ``j m + i`` is
    ``y_i^(j)`` (``m`` components), the layout of the controller's ``ref``.

Examples
--------
>>> from flatdesign import registry
>>> loop = InnerLoop(registry.get(registry.BUILTIN_PLANTS[0]))  # the article's robot
>>> loop.order, loop.flat_dimension, loop.actuator_names
(2, 2, ('w_R', 'w_L'))
>>> w = loop.feedback([0.0, 0.0, 0.0], [0.5], [0.1, 0.2], [0.033, 0.16, 6.67])
>>> np.round(np.array(w).ravel(), 12).tolist()        # (a_t, omega) = rho(theta = 0, u = 0.5, a)
[0.1, 0.4]
"""

from __future__ import annotations

import itertools
from functools import cached_property

import casadi as ca
import numpy as np

from flatdesign.control.actuator_ranges import ActuatorRanges
from flatdesign.errors import ParameterError, PlantDescriptionError, describe
from flatdesign.memo import Memo
from flatdesign.symbolic.casadi_bridge import make_function
from flatdesign.symbolic.derivation import cached_symbolic, derive_model, divides_by
from flatdesign.symbolic.plant import PlantModel, jet_symbol
from flatdesign.symbolic.proofs import Proof, held_input_flow
from flatdesign.validation import check_real

__all__ = ["InnerLoop", "inner_loop"]

_INNER_LOOPS = Memo("inner loop")


def inner_loop(model: PlantModel) -> InnerLoop:
    """The :class:`InnerLoop` of ``model``, built once per live model.

    Parameters
    ----------
    model : flatdesign.symbolic.plant.PlantModel
        The plant; its derivation is computed on first use.

    Returns
    -------
    InnerLoop
        The same object on every call with the same model.

    Raises
    ------
    flatdesign.errors.PlantDescriptionError
        ``model`` is not a ``PlantModel``, or its flat-output components have
        different relative degrees.

    Examples
    --------
    >>> from flatdesign import registry
    >>> model = registry.get(registry.BUILTIN_PLANTS[0])
    >>> inner_loop(model) is inner_loop(model), inner_loop(model).state_names
    (True, ('p_x', 'p_y', 'theta'))
    """
    return _INNER_LOOPS.get(model, lambda: InnerLoop(model))


class InnerLoop:
    """Named CasADi functions of one plant's derivation (see the module docstring for the vectors).

    Parameters
    ----------
    model : flatdesign.symbolic.plant.PlantModel

    Raises
    ------
    flatdesign.errors.PlantDescriptionError
        If the flat-output components have different relative degrees (one
        outer loop ``G`` of order ``r`` serves every channel).
    """

    def __init__(self, model: PlantModel):
        if not isinstance(model, PlantModel):
            raise PlantDescriptionError(f"model: expected a PlantModel, got {describe(model)}")
        self.model = model
        self.derivation = D = derive_model(model)
        self.plant = plant = D.plant
        degrees = set(D.relative_degrees)
        if len(degrees) != 1:
            raise PlantDescriptionError(
                f"plant {model.name}: the controller needs equal relative degrees on every flat-output "
                f"channel (one outer loop G of order r per channel), got {D.relative_degrees}")
        #: Relative degree ``r`` of every channel: the outer loop's order.
        self.order = degrees.pop()
        self.flat_output = tuple(plant.flat_output)
        self.flat_dimension = len(self.flat_output)
        self.plant_states = tuple(plant.state)
        self.prolongation_states = tuple(pro.state for pro in plant.prolongations)
        self.parameters = tuple(plant.parameters)
        self.prolonged_inputs = tuple(D.prolonged.inputs)
        self.plant_inputs = tuple(plant.inputs)
        self.actuators = tuple(plant.actuator_inputs)

    # ------------------------------------------------------------------ names and sizes

    @property
    def state_names(self) -> tuple:
        """Names of the plant state components (what the controller measures)."""
        return tuple(s.name for s in self.plant_states)

    @property
    def prolongation_names(self) -> tuple:
        return tuple(s.name for s in self.prolongation_states)

    @property
    def actuator_names(self) -> tuple:
        return tuple(s.name for s in self.actuators)

    @property
    def flat_output_names(self) -> tuple:
        return tuple(s.name for s in self.flat_output)

    @property
    def reference_size(self) -> int:
        """Length of the controller's ``ref`` input: ``(r + 1) m``."""
        return (self.order + 1) * self.flat_dimension

    def _inputs(self, *names):
        table = {"x": self.plant_states, "zeta": self.prolongation_states, "params": self.parameters,
                 "w": self.prolonged_inputs, "u": self.plant_inputs, "act": self.actuators,
                 "command": tuple(self.derivation.command)}
        return [(n, table[n]) for n in names]

    def _jet_symbols(self, top: int):
        """Flat-output jet symbols ``y_i^(j)``, ``j = 0..top``, derivative-major."""
        return [jet_symbol(c, j) for j in range(top + 1) for c in self.flat_output]

    # ------------------------------------------------------------------ functions

    @cached_property
    def flat_coordinates(self) -> ca.Function:
        """``(x, zeta, params) -> y_jet``: ``y, y', ..., y^(r-1)`` of the prolonged state (the flat coordinates)."""
        D = self.derivation
        coords = dict(zip(D.coordinate_jet, D.flat_coordinates))
        exprs = [coords[s] for s in self._jet_symbols(self.order - 1)]
        return make_function("fd_flat_coordinates", self._inputs("x", "zeta", "params"), [("y_jet", exprs)])

    @cached_property
    def feedback(self) -> ca.Function:
        """``rho``: ``(x, zeta, command, params) -> w`` with ``y^(r) = command`` exactly where ``det M != 0``."""
        D = self.derivation
        return make_function("fd_rho", self._inputs("x", "zeta", "command", "params"),
                             [("w", [D.feedback[s] for s in self.prolonged_inputs])])

    @cached_property
    def feedback_jacobian(self) -> ca.Function:
        """``(x, zeta, command, params) -> (d_rho_d_state, d_rho_d_command)``, from the symbolic Jacobians.

        Column-major: entry ``i + n_w j`` is ``d w_i / d (state or command)_j``,
        the state being the prolonged one (``x`` then ``zeta``).
        """
        D = self.derivation
        J_x, J_a = D.jacobians["feedback_wrt_state"], D.jacobians["feedback_wrt_command"]
        return make_function("fd_rho_jacobian", self._inputs("x", "zeta", "command", "params"),
                             [("d_rho_d_state", [J_x[i, j] for j in range(J_x.cols) for i in range(J_x.rows)]),
                              ("d_rho_d_command", [J_a[i, j] for j in range(J_a.cols) for i in range(J_a.rows)])])

    @cached_property
    def prolongation_rates(self) -> ca.Function:
        """``(x, zeta, w) -> zeta'``: the dynamics of the prolongation states (a ``w`` entry or the next state)."""
        system = self.derivation.prolonged
        rates = dict(zip(system.state, system.dynamics))
        return make_function("fd_prolongation_rates", self._inputs("x", "zeta", "w"),
                             [("zeta_dot", [rates[s] for s in self.prolongation_states])])

    @cached_property
    def carried_inputs(self) -> dict:
        """Prolongation state -> the plant input it carries (e.g. a speed state ``u`` carries ``v``).

        Only the states that carry a plant input: in a chain (a speed prolonged twice) the later
        states carry an input an earlier prolongation created (the acceleration), which no
        actuator limit bounds; they integrate their rate like any prolongation state.
        """
        inputs = set(self.plant_inputs)
        return {s: u for s, u in self.derivation.prolonged.carries.items() if u in inputs}

    @cached_property
    def plant_input_function(self) -> ca.Function:
        """``(zeta, w) -> u``: a carried plant input is its prolongation state, any other one a ``w`` entry."""
        carrier = {v: s for s, v in self.carried_inputs.items()}
        exprs = [carrier.get(u, u) for u in self.plant_inputs]
        return make_function("fd_plant_inputs", self._inputs("zeta", "w"), [("u", exprs)])

    @cached_property
    def actuator_commands(self) -> ca.Function:
        """``(x, u, params) -> act``: the inverse of the actuator model at the plant state (identity without one).

        A state-dependent actuator model (a tractor's speed ``v = v1 / cos(psi)`` behind a towed axle) is
        evaluated at ``x``; for the others ``x`` is not read.
        """
        D = self.derivation
        exprs = ([D.actuator_inverse[a] for a in self.actuators] if D.actuator_inverse else list(self.plant_inputs))
        return make_function("fd_actuator_commands", self._inputs("x", "u", "params"), [("act", exprs)])

    @cached_property
    def guarded_actuators(self) -> tuple:
        """Per actuator: whether its inverse divides by a carried input (a towed trailer's steering by its speed).

        Below the guard floor such an actuator is commanded with the carried inputs at the floor, the speed the
        linearizing feedback was evaluated at (:attr:`guarded_actuator_commands`): the steering that turns the hitch
        rate ``w`` at that speed, not ``w`` over a vanishing speed.
        """
        D = self.derivation
        carried = set(self.carried_inputs.values())
        if not D.actuator_inverse or not carried:
            return tuple(False for _ in self.actuators)
        return tuple(divides_by(D.actuator_inverse[a], carried) for a in self.actuators)

    @cached_property
    def guarded_actuator_commands(self) -> ca.Function:
        """``(x, zeta, zeta_guarded, w, params) -> act``: the actuator commands of the inner loop.

        The plant inputs come from the actual prolongation states, except for an actuator that divides by a
        carried input (:attr:`guarded_actuators`), which reads them from ``zeta_guarded`` (the guarded quantity
        at the floor); above the floor the two are the same.
        """
        x, zeta, zeta_g = (ca.SX.sym(n, k) for n, k in (("x", len(self.plant_states)),
                                                          ("zeta", len(self.prolongation_states)),
                                                          ("zeta_guarded", len(self.prolongation_states))))
        w = ca.SX.sym("w", len(self.derivation.prolonged.inputs))
        params = ca.SX.sym("params", len(self.parameters))
        act = self.actuator_commands(x, self.plant_input_function(zeta, w), params)
        if any(self.guarded_actuators):
            at_floor = self.actuator_commands(x, self.plant_input_function(zeta_g, w), params)
            act = ca.vertcat(*[at_floor[i] if g else act[i] for i, g in enumerate(self.guarded_actuators)])
        return ca.Function("fd_guarded_actuator_commands", [x, zeta, zeta_g, w, params], [act],
                           ["x", "zeta", "zeta_guarded", "w", "params"], ["act"])

    @cached_property
    def actuator_map(self) -> ca.Function:
        """``(x, act, params) -> u``: the actuator model at the plant state (identity without one)."""
        act = self.plant.actuators
        exprs = [act.plant_inputs[u] for u in self.plant_inputs] if act is not None else list(self.actuators)
        return make_function("fd_actuator_map", self._inputs("x", "act", "params"), [("u", exprs)])

    @cached_property
    def state_dependent_actuators(self) -> bool:
        """Whether the actuator model depends on the plant state (then so do the carried inputs' ranges)."""
        act = self.plant.actuators
        return act is not None and any(e.free_symbols & set(self.plant_states) for e in act.plant_inputs.values())

    @cached_property
    def actuated_dynamics(self) -> ca.Function:
        """``(x, act, params) -> x'``: the plant driven by its actuators (the article's model B)."""
        D = self.derivation
        exprs = list(D.actuated_dynamics) if D.actuated_dynamics else list(self.plant.dynamics)
        return make_function("fd_actuated_dynamics", self._inputs("x", "act", "params"), [("x_dot", exprs)])

    @cached_property
    def held_flow(self) -> ca.Function | None:
        """``(x, act, params, period) -> x_next``: the plant's exact flow with the actuators held, or None.

        None when the plant declares no :class:`~flatdesign.symbolic.plant.HeldInputFlow`.
        The flow is proved first (:func:`flatdesign.symbolic.proofs.held_input_flow`, a
        fraction of a second): one that is not proved is refused, never simulated.

        Raises
        ------
        flatdesign.errors.PlantDescriptionError
            The declared flow is refuted or not proved.
        """
        D = self.derivation
        if not D.actuated_flow:
            return None
        proof = _held_flow_proof(D)
        if not proof.holds:
            where = f" ({proof.counterexample['check']})" if proof.counterexample else ""
            raise PlantDescriptionError(
                f"FlatPlant.held_flow: expected the exact flow of the dynamics with the inputs held, got one that "
                f"is {proof.status}{where}; correct it or leave it out (the simulator then takes RK4 substeps)")
        step = self.plant.held_flow.step
        return make_function("fd_held_flow", [*self._inputs("x", "act", "params"), ("period", (step,))],
                             [("x_next", list(D.actuated_flow))])

    @cached_property
    def limit_function(self) -> ca.Function:
        """``params -> (low, high)``: ``low_i <= act_i <= high_i``."""
        ranges = self.plant.actuator_ranges
        if not ranges:
            raise PlantDescriptionError(
                f"plant {self.model.name}: the description has no actuator limits (FlatPlant.actuator_limits); "
                "the controller, the simulator and the bound need one limit per actuator input")
        return make_function("fd_actuator_limits", self._inputs("params"),
                             [("low", [ranges[a][0] for a in self.actuators]),
                              ("high", [ranges[a][1] for a in self.actuators])])

    @property
    def monitored_names(self) -> tuple:
        """Names of the monitored limits (``FlatPlant.limits``), in their order; empty without any."""
        return tuple(m.name for m in self.plant.monitored_limits)

    @cached_property
    def monitored_function(self) -> ca.Function:
        """``(x, zeta, act, params) -> value``: each monitored quantity, the plant inputs through the actuator map.

        ``value`` has one entry per :attr:`monitored_names` (none for a plant without monitored limits).
        """
        act = self.plant.actuators
        inputs = act.plant_inputs if act is not None else {}
        exprs = [m.expression.subs(inputs, simultaneous=True) for m in self.plant.monitored_limits]
        return make_function("fd_monitored_values", self._inputs("x", "zeta", "act", "params"), [("value", exprs)])

    @cached_property
    def monitored_limit_function(self) -> ca.Function:
        """``params -> (low, high)`` of the monitored limits."""
        limits = self.plant.monitored_limits
        return make_function("fd_monitored_limits", self._inputs("params"),
                             [("low", [m.low for m in limits]), ("high", [m.high for m in limits])])

    def monitored_ranges(self, params) -> ActuatorRanges | None:
        """The monitored limits' ranges for a parameter vector (an :class:`ActuatorRanges` of them), or None."""
        return self._ranges_of(self.monitored_limit_function, params) if self.plant.monitored_limits else None

    def monitored_values(self, x, zeta, act, params) -> np.ndarray:
        """Each monitored quantity at ``N`` samples: ``x (N, n_x)``, ``zeta (N, n_zeta)``, ``act (N, n_act)`` -> ``(N, k)``."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        n = x.shape[0]
        zeta = np.asarray(zeta, dtype=float).reshape(n, -1)
        act = np.asarray(act, dtype=float).reshape(n, -1)
        p = self.parameter_vector(params)
        if not self.plant.monitored_limits:
            return np.zeros((n, 0))
        f = self.monitored_function.map(n)
        with np.errstate(all="ignore"):
            out = f(x.T, zeta.T, act.T, np.tile(p[:, None], (1, n)))
        return np.array(out).reshape(-1, n).T

    def feedforward_function(self, chart: str) -> ca.Function:
        """Flat maps on ``chart``: ``(y_jet, params) -> (x, zeta, w, u, act)`` from ``y, ..., y^(r)``.

        The feedforward along a reference: every quantity of the plant from
        the flat output's derivatives alone. Where the chart is singular
        (e.g. zero flat velocity) the values are not finite.
        """
        return self._feedforward_functions[self.chart_name(chart)]

    @cached_property
    def chart_names(self) -> tuple:
        return tuple(c.name for c in self.derivation.charts)

    def chart_name(self, chart) -> str:
        if chart not in self.chart_names:
            raise ParameterError(f"chart: expected one of {self.chart_names}, got {describe(chart)}")
        return chart

    def chart_for_direction(self, direction: int) -> str:
        """The chart whose sign assumption on the guarded quantity matches ``direction`` (+1 or -1)."""
        guard = self.plant.guard
        for chart in self.derivation.charts:
            if guard is not None and chart.signs.get(guard.quantity) == direction:
                return chart.name
        if len(self.chart_names) == 1:
            return self.chart_names[0]
        raise ParameterError(f"direction: no chart of plant {self.model.name} has the sign {direction!r} "
                             f"on its guarded quantity (charts: {self.chart_names})")

    @cached_property
    def _feedforward_functions(self) -> dict:
        out = {}
        jet = [("y_jet", self._jet_symbols(self.order)), ("params", self.parameters)]
        for c in self.derivation.charts:
            D = self.derivation
            outputs = [("x", [c.state[s] for s in self.plant_states]),
                       ("zeta", [c.state[s] for s in self.prolongation_states]),
                       ("w", [c.inputs[s] for s in self.prolonged_inputs]),
                       ("u", [c.plant_inputs[s] for s in self.plant_inputs]),
                       ("act", [c.actuators[a] for a in self.actuators] if D.actuator_inverse
                        else [c.plant_inputs[s] for s in self.plant_inputs])]
            out[c.name] = make_function(f"fd_feedforward_{c.name}", jet, outputs)
        return out

    # ------------------------------------------------------------------ numbers

    def parameter_vector(self, values) -> np.ndarray:
        """``FlatPlant.parameters`` as a float vector from a mapping TOML key -> value (or a sequence)."""
        if isinstance(values, dict):
            keys = self.model.parameter_keys
            missing = [k for k in keys if k not in values]
            if missing:
                raise ParameterError(f"params: expected a value for {', '.join(missing)} (plant {self.model.name})")
            return np.array([float(values[k]) for k in keys])
        if isinstance(values, np.ndarray) and values.dtype.kind == "f":
            arr = values.reshape(-1)
        else:
            if isinstance(values, (str, bytes)) or not hasattr(values, "__len__"):
                raise ParameterError(f"params: expected {len(self.parameters)} numbers "
                                     f"({', '.join(self.model.parameter_keys)}), got {describe(values)}")
            arr = np.array([check_real(f"params[{i}]", v) for i, v in enumerate(values)])
        if arr.shape != (len(self.parameters),):
            raise ParameterError(f"params: expected {len(self.parameters)} values "
                                 f"({', '.join(self.model.parameter_keys)}), got shape {arr.shape}")
        return arr

    def ranges(self, params) -> ActuatorRanges:
        """The actuators' ranges ``low_i <= act_i <= high_i`` for a parameter vector."""
        return self._ranges_of(self.limit_function, params)

    def _ranges_of(self, function, params) -> ActuatorRanges:
        """``function``'s ``(low, high)`` at a parameter vector, as ranges (the actuators' or the monitored ones)."""
        low, high = function(self.parameter_vector(params))
        return ActuatorRanges(tuple(np.array(low).reshape(-1)), tuple(np.array(high).reshape(-1)))

    def carried_input_ranges(self, params, x=None) -> dict:
        """Prolongation state -> ``(low, high)`` of the plant input it carries within the actuator ranges.

        The least and the largest ``actuator_map_j`` over the corners of the
        box of actuator ranges: exact for the linear actuator models of the
        built-in plants (and for any map monotone in each actuator). A
        state-dependent actuator model is evaluated at the plant state ``x``
        (default zero: for a trailer's ``v1 = v cos(psi)`` the widest range);
        the controller step clamps with :meth:`carried_range_expressions` at
        the measured state instead.
        """
        p = self.parameter_vector(params)
        x = np.zeros(len(self.plant_states)) if x is None else np.asarray(x, dtype=float).reshape(-1)
        ranges = self.ranges(p)
        index = {u: j for j, u in enumerate(self.plant_inputs)}
        corners = np.array(list(itertools.product(*zip(ranges.low, ranges.high))))
        n = len(corners)
        values = np.array(self.actuator_map.map(n)(np.tile(x[:, None], n), corners.T, np.tile(p[:, None], n)))
        return {s: (float(values[index[u]].min()), float(values[index[u]].max()))
                for s, u in self.carried_inputs.items()}

    def carried_range_expressions(self, x, params) -> dict:
        """:meth:`carried_input_ranges` at a symbolic plant state ``x`` (CasADi): ``s -> (low, high)``.

        The least and largest of ``actuator_map_j`` over the corners of the actuator box, at ``x``.
        """
        ranges = self.ranges(np.array(params, dtype=float).reshape(-1))
        index = {u: j for j, u in enumerate(self.plant_inputs)}
        values = [self.actuator_map(x, ca.DM(list(corner)), params)
                  for corner in itertools.product(*zip(ranges.low, ranges.high))]
        out = {}
        for s, u in self.carried_inputs.items():
            column = [v[index[u]] for v in values]
            low, high = column[0], column[0]
            for c in column[1:]:
                low, high = ca.fmin(low, c), ca.fmax(high, c)
            out[s] = (low, high)
        return out

    def carried_input_bounds(self, params) -> dict:
        """Prolongation state -> the largest ``|u_j|`` of the plant input it carries (of :meth:`carried_input_ranges`)."""
        return {s: max(-lo, hi) for s, (lo, hi) in self.carried_input_ranges(params).items()}

    def feedforward(self, y_jet, params, chart) -> dict:
        """Vectorized flat maps: ``y_jet (N, (r+1) m)`` -> ``{"x", "zeta", "w", "u", "act"}``, each ``(N, k)``."""
        jet = np.asarray(y_jet, dtype=float)
        if jet.ndim == 1:
            jet = jet[None, :]
        if jet.ndim != 2 or jet.shape[1] != self.reference_size:
            raise ParameterError(f"y_jet: expected shape (N, {self.reference_size}), got {np.shape(y_jet)}")
        n = jet.shape[0]
        p = self.parameter_vector(params)
        f = self.feedforward_function(chart).map(n)
        with np.errstate(all="ignore"):
            out = f(jet.T, np.tile(p[:, None], (1, n)))
        return {name: np.array(v).T.reshape(n, -1) for name, v in zip(f.name_out(), out)}


def _held_flow_proof(D) -> Proof:
    """:func:`~flatdesign.symbolic.proofs.held_input_flow` of ``D``, through the package's cache of results.

    The proof is deterministic (its sampling is seeded), so a verdict of the same code on the same
    derivation is the proof's own.
    """
    return cached_symbolic("proof-held-flow", D, lambda: held_input_flow(D), Proof)
