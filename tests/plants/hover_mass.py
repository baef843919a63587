"""A hovering point mass: a rotor that can only push, and a side thruster that pushes both ways.

State ``(p_x, p_y, v_x, v_y)``, inputs the side force ``F_x`` and the lift ``F_y``:
``p' = v``, ``m v' = F - c v - m g e_y``. The flat output is the position (relative
degrees (2, 2), no prolongation, one chart). The lift is a rotor's thrust:
``0 <= F_y <= F_lift`` (it cannot pull the mass down), the side force is
``|F_x| <= F_side``; each is clipped on its own. It is the test plant of
asymmetric actuator ranges: hovering needs ``F_y = m g``, a descent faster
than free fall needs a lift below zero. Its vertical speed is a *monitored* limit,
``-v_down <= v_y <= v_up`` (checked and reported, not saturated), as is the total
force ``|F_x^2 + F_y^2| <= F_frame^2`` the frame can carry, an expression of actuators
(a single bound, as for an actuator limit).
"""

import sympy as sp

from flatdesign.symbolic.plant import FlatChart, FlatPlant, InitialValue, PlantModel, PlantParameter, jet_symbol

p_x, p_y, v_x, v_y = sp.symbols("p_x p_y v_x v_y", real=True)
F_x, F_y = sp.symbols("F_x F_y", real=True)
m, c, g, F_side, F_lift, v_up, v_down, F_frame = sp.symbols("m c g F_side F_lift v_up v_down F_frame",
                                                          positive=True)


def plant() -> FlatPlant:
    return FlatPlant(
        name="hover_mass",
        state=(p_x, p_y, v_x, v_y),
        inputs=(F_x, F_y),
        dynamics=(v_x, v_y, (F_x - c * v_x) / m, (F_y - c * v_y) / m - g),
        flat_output=(p_x, p_y),
        parameters=(m, c, g, F_side, F_lift, v_up, v_down, F_frame),
        charts=(FlatChart("everywhere", signs={}, state={v_x: jet_symbol(p_x, 1), v_y: jet_symbol(p_y, 1)}),),
        actuator_limits={F_x: F_side, F_y: (0, F_lift)},
        saturation="clip",
        limits={v_y: (-v_down, v_up), F_x**2 + F_y**2: F_frame**2},
    )


MODEL = PlantModel(
    name="hover_mass",
    description="hovering point mass (a push-only rotor and a side thruster in, position out)",
    flat_plant=plant,
    parameters=(
        PlantParameter("mass", m, "kg", (0.01, 100.0), "from a 10 g toy to a 100 kg drone"),
        PlantParameter("drag", c, "kg/s", (1e-4, 100.0), "linear air drag"),
        PlantParameter("gravity", g, "m/s^2", (0.1, 30.0), "from a small moon to Jupiter"),
        PlantParameter("side_force_max", F_side, "N", (1e-3, 1e4), "the side thruster, both ways", kind="limit"),
        PlantParameter("lift_max", F_lift, "N", (1e-3, 1e4), "the rotor's largest thrust (it cannot pull)",
                       kind="limit"),
        PlantParameter("climb_max", v_up, "m/s", (1e-3, 100.0), "the fastest climb (monitored)", kind="limit"),
        PlantParameter("descent_max", v_down, "m/s", (1e-3, 100.0), "the fastest descent (monitored)", kind="limit"),
        PlantParameter("frame_force_max", F_frame, "N", (1e-3, 1e4), "the largest force the frame carries "
                       "(monitored)", kind="limit"),
    ),
    initial=(
        InitialValue("position", (p_x, p_y), "m, m", required=True),
        InitialValue("velocity", (v_x, v_y), "m/s, m/s"),
    ),
    command_names=("a_x", "a_y"),
)
