"""A planar VTOL (a planar quadrotor): thrust and torque in, position out; the thrust prolonged twice.

State ``(p_x, p_z, theta, v_x, v_z, omega)``: ``m p'' = T (-sin theta, cos theta) - m g e_z``,
``J theta'' = tau``. The flat output is the position: ``p''`` holds the thrust but not the torque, so
the thrust is prolonged twice (``T -> f``, ``f' = f_1``; ``f_1 -> f_1s``, ``f_1s' = f_2``) and both channels have
relative degree 4, ``det M = f / (J m^2)``: singular at zero thrust (a free fall cannot be
steered), guarded by a floor. The rotors only push, ``0 <= T <= T_max``; ``|tau| <= tau_max``; the
pitch is monitored within ``+-theta_max``.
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

p_x, p_z, theta, v_x, v_z, omega = sp.symbols("p_x p_z theta v_x v_z omega", real=True)
T, tau = sp.symbols("T tau", real=True)
# the thrust prolonged twice: the state f carries T, f_1 = f' its rate, the input f_2 = f''
f, f_1, f_1s, f_2 = sp.symbols("f f_1 f_1s f_2", real=True)
m, J, g, T_max, tau_max, theta_max = sp.symbols("m J g T_max tau_max theta_max", positive=True)


def plant() -> FlatPlant:
    x2, z2 = jet_symbol(p_x, 2), jet_symbol(p_z, 2) + g
    x3, z3 = jet_symbol(p_x, 3), jet_symbol(p_z, 3)
    norm2 = x2**2 + z2**2
    return FlatPlant(
        name="planar_vtol",
        state=(p_x, p_z, theta, v_x, v_z, omega),
        inputs=(T, tau),
        dynamics=(v_x, v_z, omega, -T * sp.sin(theta) / m, T * sp.cos(theta) / m - g, tau / J),
        flat_output=(p_x, p_z),
        parameters=(m, J, g, T_max, tau_max, theta_max),
        prolongations=(Prolongation(input=T, state=f, derivative=f_1),
                       Prolongation(input=f_1, state=f_1s, derivative=f_2)),
        charts=(FlatChart("upright", signs={f: 1},
                          state={v_x: jet_symbol(p_x, 1), v_z: jet_symbol(p_z, 1), theta: sp.atan2(-x2, z2),
                                 omega: (x2 * z3 - z2 * x3) / norm2, f: m * sp.sqrt(norm2),
                                 f_1s: m * (x2 * x3 + z2 * z3) / sp.sqrt(norm2)}),),
        angles=(theta,),
        actuator_limits={T: (0, T_max), tau: tau_max},
        saturation="clip",
        guard=SingularityGuard(f, 0.1, "N"),
        limits={theta: theta_max},
    )


MODEL = PlantModel(
    name="planar_vtol",
    description="planar VTOL (thrust and torque in, position out)",
    flat_plant=plant,
    parameters=(
        PlantParameter("mass", m, "kg", (0.01, 100.0), "the vehicle's mass"),
        PlantParameter("inertia", J, "kg m^2", (1e-5, 100.0), "its pitch inertia"),
        PlantParameter("gravity", g, "m/s^2", (0.1, 30.0), "the local gravity"),
        PlantParameter("thrust_max", T_max, "N", (1e-3, 1e4), "the rotors' largest thrust (they only push)",
                       kind="limit"),
        PlantParameter("torque_max", tau_max, "N m", (1e-5, 1e3), "the largest pitch torque", kind="limit"),
        PlantParameter("pitch_max", theta_max, "rad", (0.01, 1.5), "the largest pitch (monitored)", kind="limit"),
    ),
    initial=(
        InitialValue("position", (p_x, p_z), "m, m", required=True),
        InitialValue("thrust", (f,), "N"),
    ),
    command_names=("snap_x", "snap_z"),
)
