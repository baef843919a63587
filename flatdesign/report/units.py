"""SI units of a plant's signals, read from its description (no plant is named here).

* plant and prolongation states: from the plant's ``[initial]`` keys
  (:class:`~flatdesign.symbolic.plant.InitialValue`: ``"m, m, rad"`` for
  three states, or one unit for all);
* actuators: the unit of the parameter that is an actuator's limit
  (``|w_R| <= w_max``, ``w_max`` in rad/s);
* the reference jet: the flat output's unit over ``s^k`` for its ``k``-th derivative.

A signal whose unit the description does not give gets ``""``.

Examples
--------
>>> from flatdesign.simulation.design import load_design
>>> state_units(load_design("default").model)
('m', 'm', 'rad')
>>> actuator_units(load_design("dynamic").model)
('N m', 'N m')
>>> derivative_unit("m", 2), derivative_unit("rad", 1), derivative_unit("", 1)
('m/s^2', 'rad/s', '1/s')
>>> energy_unit(("m/s", "rad"))
'(m/s)^2 s + rad^2 s'
"""

from __future__ import annotations

__all__ = ["state_units", "prolongation_units", "actuator_units", "flat_output_units", "derivative_unit",
           "energy_unit"]


def _units_by_symbol(model) -> dict:
    out = {}
    for item in model.initial:
        units = [u.strip() for u in item.unit.split(",")]
        if len(units) != len(item.symbols):
            units = [item.unit.strip()] * len(item.symbols)
        out.update(zip(item.symbols, units))
    return out


def state_units(model) -> tuple:
    """Units of the plant state components, in the plant's order."""
    units = _units_by_symbol(model)
    return tuple(units.get(s, "") for s in model.plant.state)


def prolongation_units(model) -> tuple:
    """Units of the prolongation states (the controller's), in the plant's order."""
    units = _units_by_symbol(model)
    return tuple(units.get(p.state, "") for p in model.plant.prolongations)


def actuator_units(model) -> tuple:
    """Units of the actuator inputs: each that of the parameter bounding it, if its limit is one parameter."""
    return model.actuator_units()


def flat_output_units(model) -> tuple:
    """Units of the flat-output components (each is a plant state)."""
    units = dict(zip(model.plant.state, state_units(model)))
    return tuple(units.get(c, "") for c in model.plant.flat_output)


def derivative_unit(unit: str, order: int) -> str:
    """The unit of the ``order``-th time derivative of a signal in ``unit``."""
    if order == 0:
        return unit
    per = "s" if order == 1 else f"s^{order}"
    return f"{unit or '1'}/{per}"


def energy_unit(units) -> str:
    """The unit of ``actuator_energy``: the sum over the actuators of each one's integral of its square in time."""
    def squared(u):
        return f"({u})^2 s" if "/" in u or " " in u else f"{u}^2 s"
    return " + ".join(dict.fromkeys(squared(u) for u in units if u))
