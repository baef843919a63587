"""A chain of prolongations: a unicycle whose speed is prolonged twice and its turn rate once.

State ``(p_x, p_y, theta)``, inputs the speed ``v`` and the turn rate
``omega``. The speed becomes the state ``s`` with rate ``a``, and that rate
in turn the state ``a_s`` with rate ``j`` (the jerk): a chain, the second
prolongation acting on an input the first created. The turn rate becomes
``w`` with rate ``alpha``. The prolonged system ``(p, theta, s, a_s, w)`` has
relative degrees (3, 3) and ``det M = s``: the controller keeps the speed above
a floor. The limits are on the plant's own inputs, ``|v| <= v_max`` and
``|omega| <= w_max``; no actuator limit bounds the intermediate ``a_s``.
"""

import sympy as sp

from flatdesign.symbolic.plant import (
    FlatChart,
    FlatPlant,
    InitialValue,
    PlantModel,
    PlantParameter,
    Prolongation,
    SingularityGuard,
    jet_symbol,
)

p_x, p_y, theta = sp.symbols("p_x p_y theta", real=True)
v, omega = sp.symbols("v omega", real=True)            # the plant's inputs
s, a, j = sp.symbols("s a j", real=True)               # speed state, its rate, the jerk
a_s = sp.Symbol("a_s", real=True)                       # the rate as a state: the chain's second link
w, alpha = sp.symbols("w alpha", real=True)            # turn-rate state and its rate
v_max, w_max = sp.symbols("v_max w_max", positive=True)


def plant() -> FlatPlant:
    d1 = (jet_symbol(p_x, 1), jet_symbol(p_y, 1))
    d2 = (jet_symbol(p_x, 2), jet_symbol(p_y, 2))
    speed = sp.sqrt(d1[0] ** 2 + d1[1] ** 2)
    return FlatPlant(
        name="jerk_unicycle",
        state=(p_x, p_y, theta),
        inputs=(v, omega),
        dynamics=(v * sp.cos(theta), v * sp.sin(theta), omega),
        flat_output=(p_x, p_y),
        parameters=(v_max, w_max),
        prolongations=(Prolongation(v, s, a), Prolongation(a, a_s, j), Prolongation(omega, w, alpha)),
        charts=(FlatChart("forward", signs={s: 1}, state={
            theta: sp.atan2(d1[1], d1[0]), s: speed,
            a_s: (d1[0] * d2[0] + d1[1] * d2[1]) / speed,
            w: (d1[0] * d2[1] - d1[1] * d2[0]) / speed**2}),),
        angles=(theta,),
        actuator_limits={v: v_max, omega: w_max},
        saturation="clip",
        guard=SingularityGuard(s, 0.02, "m/s"),
    )


MODEL = PlantModel(
    name="jerk_unicycle",
    description="unicycle with its speed prolonged twice (jerk in) and its turn rate once",
    flat_plant=plant,
    parameters=(
        PlantParameter("speed_max", v_max, "m/s", (0.01, 100.0), "the speed limit", kind="limit"),
        PlantParameter("turn_rate_max", w_max, "rad/s", (0.01, 100.0), "the turn-rate limit", kind="limit"),
    ),
    initial=(
        InitialValue("position", (p_x, p_y), "m, m", required=True),
        InitialValue("heading", (theta,), "rad", required=True),
        InitialValue("speed", (s,), "m/s"),
        InitialValue("acceleration", (a_s,), "m/s^2"),
        InitialValue("turn_rate", (w,), "rad/s"),
    ),
    command_names=("j_x", "j_y"),
)
