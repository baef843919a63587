"""A car towing one trailer, with the car's own actuators: its speed and its steering angle.

The hitch is at the car's rear axle, ``d`` ahead of the trailer's axle; the flat output is the
trailer's axle midpoint ``p``. State ``(p_x, p_y, theta, psi)``: ``theta`` the trailer's heading,
``psi`` the hitch angle (the car's heading minus the trailer's). Plant inputs: the trailer's speed
``v1`` and the hitch angle's rate ``w``:

    p' = v1 (cos theta, sin theta),  theta' = v1 tan(psi) / d,  psi' = w.

The trailer's speed is prolonged twice (a chain: ``v1 -> s``, ``s' = b``, ``b' = j``), so both
flat-output channels have relative degree 3 and ``det M = s^2 / (d cos^2 psi)``.

The actuators are the car's speed ``v`` and steering angle ``phi`` (wheelbase ``L``), a model that
reads the state: ``v1 = v cos(psi)``, ``w = v tan(phi) / L - v sin(psi) / d``. Its flat maps hold
no state once the chart's ``psi = atan(d kappa)`` is put in (``kappa`` the flat output's curvature).
Limits: ``|v| <= v_max``, ``|phi| <= phi_max`` (clipped each on its own), and the hitch angle is
monitored within ``+-pi/2`` (at ``pi/2`` the car stands across the trailer: jackknifed).
"""

import sympy as sp

from flatdesign.symbolic.plant import (
    Actuators,
    FlatChart,
    FlatPlant,
    InitialValue,
    PlantModel,
    PlantParameter,
    Prolongation,
    SingularityGuard,
    jet_symbol,
)

p_x, p_y, theta, psi = sp.symbols("p_x p_y theta psi", real=True)
v1, w = sp.symbols("v1 w", real=True)
s, a, b, j = sp.symbols("s a b j", real=True)  # the trailer's speed, its rate, their chain, the jerk input
v, phi = sp.symbols("v phi", real=True)
L, d, phi_max, v_max = sp.symbols("L d phi_max v_max", positive=True)
HALF_TURN = (-sp.pi / 2, sp.pi / 2)


def plant() -> FlatPlant:
    x1, y1 = jet_symbol(p_x, 1), jet_symbol(p_y, 1)
    x2, y2 = jet_symbol(p_x, 2), jet_symbol(p_y, 2)
    speed = sp.sqrt(x1**2 + y1**2)
    curvature = (x1 * y2 - y1 * x2) / speed**3
    return FlatPlant(
        name="car_trailer",
        state=(p_x, p_y, theta, psi),
        inputs=(v1, w),
        dynamics=(v1 * sp.cos(theta), v1 * sp.sin(theta), v1 * sp.tan(psi) / d, w),
        flat_output=(p_x, p_y),
        parameters=(L, d, phi_max, v_max),
        prolongations=(Prolongation(input=v1, state=s, derivative=a), Prolongation(input=a, state=b, derivative=j)),
        actuators=Actuators(inputs=(v, phi), plant_inputs={v1: v * sp.cos(psi),
                                                           w: v * sp.tan(phi) / L - v * sp.sin(psi) / d}),
        charts=(FlatChart("forward", signs={s: 1},
                          state={s: speed, theta: sp.atan2(y1, x1), psi: sp.atan(d * curvature),
                                 b: (x1 * x2 + y1 * y2) / speed},
                          intervals={phi: HALF_TURN, psi: HALF_TURN}),),
        angles=(theta, psi),
        actuator_limits={v: v_max, phi: phi_max},
        saturation="clip",
        guard=SingularityGuard(s, 0.05, "m/s"),
        limits={psi: HALF_TURN},
    )


MODEL = PlantModel(
    name="car_trailer",
    description="car towing one trailer (the car's speed and steering in, the trailer's axle midpoint out)",
    flat_plant=plant,
    parameters=(
        PlantParameter("wheelbase", L, "m", (0.05, 10.0), "the car's distance between its axles"),
        PlantParameter("hitch_length", d, "m", (0.05, 20.0), "from the hitch (the car's rear axle) to the "
                       "trailer's axle"),
        PlantParameter("steering_max", phi_max, "rad", (0.01, 1.5), "the car's steering limit", kind="limit"),
        PlantParameter("speed_max", v_max, "m/s", (0.01, 50.0), "the car's speed limit", kind="limit"),
    ),
    initial=(
        InitialValue("pose", (p_x, p_y, theta), "m, m, rad", required=True),
        InitialValue("hitch", (psi,), "rad"),
        InitialValue("speed", (s,), "m/s"),
    ),
    command_names=("j_x", "j_y"),
)
