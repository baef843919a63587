"""A fourth plant in one file: a planar point mass with linear drag, pushed by two forces.

State ``(p_x, p_y, v_x, v_y)``, inputs the forces ``(F_x, F_y)``:
``p' = v``, ``m v' = F - c v``. The flat output is the position; its relative
degrees are (2, 2) without any prolongation, ``det M = 1 / m^2`` vanishes
nowhere (no guard), there is no actuator model (the forces are the
actuators, each limited to ``F_max`` and clipped on its own) and one chart
covers everything. It exercises what the built-in plants do not. It declares no
``PlantExtras``: every stage serves it generically (``tests/test_plant_extras.py`` gives
it a speed bound and an older design-file table of its own).
"""

import sympy as sp

from flatdesign.symbolic.plant import FlatChart, FlatPlant, InitialValue, PlantModel, PlantParameter, jet_symbol

p_x, p_y, v_x, v_y = sp.symbols("p_x p_y v_x v_y", real=True)
F_x, F_y = sp.symbols("F_x F_y", real=True)
m, c, F_max = sp.symbols("m c F_max", positive=True)


def plant() -> FlatPlant:
    return FlatPlant(
        name="point_mass",
        state=(p_x, p_y, v_x, v_y),
        inputs=(F_x, F_y),
        dynamics=(v_x, v_y, (F_x - c * v_x) / m, (F_y - c * v_y) / m),
        flat_output=(p_x, p_y),
        parameters=(m, c, F_max),
        charts=(FlatChart("everywhere", signs={}, state={v_x: jet_symbol(p_x, 1), v_y: jet_symbol(p_y, 1)}),),
        actuator_limits={F_x: F_max, F_y: F_max},
        saturation="clip",
    )


MODEL = PlantModel(
    name="point_mass",
    description="planar point mass with linear drag (forces in, position out)",
    flat_plant=plant,
    parameters=(
        PlantParameter("mass", m, "kg", (0.01, 1000.0), "from a 10 g puck to a 1 t hovercraft"),
        PlantParameter("drag", c, "kg/s", (1e-4, 1000.0), "linear drag from an air table to water"),
        PlantParameter("force_max", F_max, "N", (1e-3, 1e5), "a thruster of 1 mN to 100 kN", kind="limit"),
    ),
    initial=(
        InitialValue("position", (p_x, p_y), "m, m", required=True),
        InitialValue("velocity", (v_x, v_y), "m/s, m/s"),
    ),
    command_names=("a_x", "a_y"),
)
