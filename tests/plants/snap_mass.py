"""A planar point mass driven through three integrators: the snap (fourth derivative of the position) in.

State ``(p, v, a, j)`` per axis, inputs the snap ``(s_x, s_y)``, ``|s_i| <= s_max`` clipped on its own.
The flat output is the position, of relative degree 4 on both channels (no prolongation, one chart,
no guard): the test plant of a spline reference the plant needs of degree 7, above the default 5.
"""

import sympy as sp

from flatdesign.symbolic.plant import FlatChart, FlatPlant, InitialValue, PlantModel, PlantParameter, jet_symbol

p_x, p_y, v_x, v_y, a_x, a_y, j_x, j_y = sp.symbols("p_x p_y v_x v_y a_x a_y j_x j_y", real=True)
s_x, s_y = sp.symbols("s_x s_y", real=True)
s_max = sp.Symbol("s_max", positive=True)


def plant() -> FlatPlant:
    chart = {v_x: jet_symbol(p_x, 1), v_y: jet_symbol(p_y, 1), a_x: jet_symbol(p_x, 2), a_y: jet_symbol(p_y, 2),
             j_x: jet_symbol(p_x, 3), j_y: jet_symbol(p_y, 3)}
    return FlatPlant(
        name="snap_mass",
        state=(p_x, p_y, v_x, v_y, a_x, a_y, j_x, j_y),
        inputs=(s_x, s_y),
        dynamics=(v_x, v_y, a_x, a_y, j_x, j_y, s_x, s_y),
        flat_output=(p_x, p_y),
        parameters=(s_max,),
        charts=(FlatChart("everywhere", signs={}, state=chart),),
        actuator_limits={s_x: s_max, s_y: s_max},
        saturation="clip",
    )


MODEL = PlantModel(
    name="snap_mass",
    description="planar point mass behind three integrators (snap in, position out)",
    flat_plant=plant,
    parameters=(PlantParameter("snap_max", s_max, "m/s^4", (1e-3, 1e6), "the largest snap", kind="limit"),),
    initial=(InitialValue("position", (p_x, p_y), "m, m", required=True),),
    command_names=("s_x", "s_y"),
)
