"""The kinematic car-like robot: rear-axle midpoint out, speed and steering angle in.

Plant (model A): state ``(p_x, p_y, theta)``, with ``p`` the rear-axle
midpoint, plant inputs the speed ``v`` and the path curvature ``kappa``:
``p_x' = v cos theta``, ``p_y' = v sin theta``, ``theta' = v kappa``. Writing
the turn through the curvature keeps the model affine in its inputs, so the
linearizing feedback exists; the steering angle comes in through the
actuator model.

* **Prolongation** of the speed: state ``u`` (the speed), ``u' = a_t``;
  relative degrees (2, 2), ``p'' = a_t n(theta) + u^2 kappa n(theta)^perp``,
  ``det M = u^2``: singular at standstill, so the controller keeps ``|u|``
  above a floor.
* **Actuators** (model B, the real car): the speed command ``v_cmd`` and the
  front-wheel steering angle ``delta``, ``v = v_cmd`` and
  ``kappa = tan(delta) / L`` with wheelbase ``L``, so
  ``theta' = v_cmd tan(delta) / L``. The inverse is ``delta = atan(L kappa)``
  (what ``sympy.solve`` returns); the proofs show it is the only one with
  ``|delta| < pi/2`` (``atan(L tan(delta) / L) = delta`` there).
* **Limits**: ``|v_cmd| <= speed_max`` and ``|delta| <= steering_max``
  (``< pi/2``), independent of each other, so each is clipped on its own.
* **Charts**: forward (``u > 0``, heading along the velocity) and reverse
  (``u < 0``, heading against it), both with ``delta in (-pi/2, pi/2)``.
"""

from __future__ import annotations

import sympy as sp

from flatdesign.symbolic.derivation import Derivation, derive_model
from flatdesign.symbolic.plant import (
    Actuators,
    FlatChart,
    FlatPlant,
    HeldInputFlow,
    InitialValue,
    PlantExtras,
    PlantModel,
    PlantParameter,
    Prolongation,
    SingularityGuard,
    jet_symbol,
    planar_arc_flow,
)

p_x, p_y = sp.symbols("p_x p_y", real=True)
theta = sp.Symbol("theta", real=True)
v, kappa = sp.symbols("v kappa", real=True)
u, a_t = sp.symbols("u a_t", real=True)
v_cmd, delta = sp.symbols("v_cmd delta", real=True)
L = sp.Symbol("L", positive=True)
delta_max, v_max = sp.symbols("delta_max v_max", positive=True)
h = sp.Symbol("h", positive=True)  # a held sample's length

COMMAND_NAMES = ("a_x", "a_y")
STEERING = (-sp.pi / 2, sp.pi / 2)  # the front wheels never turn across the axle


def plant() -> FlatPlant:
    """The car description (unicycle with curvature input, prolonged in the speed, actuated by the steering)."""
    pxd, pyd = jet_symbol(p_x, 1), jet_symbol(p_y, 1)
    speed = sp.sqrt(pxd**2 + pyd**2)
    return FlatPlant(
        name="car",
        state=(p_x, p_y, theta),
        inputs=(v, kappa),
        dynamics=(v * sp.cos(theta), v * sp.sin(theta), v * kappa),
        flat_output=(p_x, p_y),
        parameters=(L, delta_max, v_max),
        prolongations=(Prolongation(input=v, state=u, derivative=a_t),),
        actuators=Actuators(inputs=(v_cmd, delta), plant_inputs={v: v_cmd, kappa: sp.tan(delta) / L}),
        charts=(
            FlatChart("forward", signs={u: 1}, state={u: speed, theta: sp.atan2(pyd, pxd)},
                      intervals={delta: STEERING}),
            FlatChart("reverse", signs={u: -1}, state={u: -speed, theta: sp.atan2(-pyd, -pxd)},
                      intervals={delta: STEERING}),
        ),
        angles=(theta,),
        actuator_limits={v_cmd: v_max, delta: delta_max},
        # The speed and the steering limits are independent: clip each on its own.
        saturation="clip",
        # rho divides by u^2 (det M = u^2): keep |u| >= 5 cm/s.
        guard=SingularityGuard(u, 0.05, "m/s"),
        # Speed and steering held over a sample: constant v and curvature, an exact circular arc.
        held_flow=HeldInputFlow(h, planar_arc_flow((p_x, p_y), theta, v, v * kappa, h)),
    )


MODEL = PlantModel(
    name="car",
    description="kinematic car-like robot (speed and steering angle in, rear-axle midpoint out)",
    flat_plant=plant,
    parameters=(
        PlantParameter("wheelbase", L, "m", (0.05, 10.0),
                       "the distance between the axles, from a 5 cm model car to a 10 m truck"),
        PlantParameter("steering_max", delta_max, "rad", (0.01, 1.5),
                       "a steering-angle limit below pi/2 (at pi/2 the front wheels stand across the axle "
                       "and the curvature is infinite); real cars steer about 0.5-0.7 rad", kind="limit"),
        PlantParameter("speed_max", v_max, "m/s", (0.01, 50.0),
                       "a speed limit from 1 cm/s to 50 m/s (180 km/h)", kind="limit"),
    ),
    initial=(
        InitialValue("pose", (p_x, p_y, theta), "m, m, rad", required=True),
        InitialValue("speed", (u,), "m/s"),
    ),
    command_names=COMMAND_NAMES,
    # |p'| = |u| <= speed_max: the plausibility check's speed bound.
    extras=PlantExtras(flat_speed_bound=lambda values: values["speed_max"]),
)


def derivation() -> Derivation:
    """The car derivation, computed once per process."""
    return derive_model(MODEL)
