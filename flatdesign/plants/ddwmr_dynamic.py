"""The dynamic DDWMR: the article's "further work", through the same pipeline.

State ``(p_x, p_y, theta, v, omega)``, plant inputs the traction force ``F``
and the yaw torque ``tau``: ``v' = F / m`` and ``omega' = tau / J``. The flat
output is again the axle midpoint. One Class I prolongation, of the force
(``f' = f_dot``), makes it static-feedback linearizable with relative degrees
(3, 3): the linearized plant is two chains of three integrators, ``p''' = j``.
``det M = v / (m J)``: the feedback is singular at standstill, so the
controller keeps ``|v|`` above a floor (:class:`SingularityGuard`).

**Actuators.** The wheel torques ``(tau_R, tau_L)`` in N m, right-handed like
the kinematic model's wheels: each wheel pushes the robot with ``tau / r`` at
its contact point, the right one at ``-d/2`` along the body's left axis, so

* ``F = (tau_R + tau_L) / r``,
* ``tau = d (tau_R - tau_L) / (2 r)``: a larger right-wheel torque turns the
  robot counter-clockwise (``omega`` grows), as a faster right wheel does in
  ``theta' = r (w_R - w_L) / d``.

Each torque is limited, ``|tau_R|, |tau_L| <= torque_max``; the controller
scales both by one factor when one would exceed it (which keeps the ratio of
force to yaw torque). Wheel inertia and rolling friction are neglected (they
would add to ``m`` and ``J``).
"""

from __future__ import annotations

import sympy as sp

from flatdesign.symbolic.derivation import Derivation, derive_model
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

p_x, p_y = sp.symbols("p_x p_y", real=True)
theta, v, omega = sp.symbols("theta v omega", real=True)
F, tau, f, f_dot = sp.symbols("F tau f f_dot", real=True)
tau_R, tau_L = sp.symbols("tau_R tau_L", real=True)
r, d = sp.symbols("r d", positive=True)
m, J = sp.symbols("m J", positive=True)
tau_max = sp.Symbol("tau_max", positive=True)

COMMAND_NAMES = ("j_x", "j_y")


def plant() -> FlatPlant:
    """The dynamic DDWMR description (forces in, prolonged in the force, actuated by the wheel torques)."""
    d1 = (jet_symbol(p_x, 1), jet_symbol(p_y, 1))
    d2 = (jet_symbol(p_x, 2), jet_symbol(p_y, 2))
    speed = sp.sqrt(d1[0] ** 2 + d1[1] ** 2)
    turn = (d1[0] * d2[1] - d1[1] * d2[0]) / speed**2
    along = (d1[0] * d2[0] + d1[1] * d2[1]) / speed
    return FlatPlant(
        name="ddwmr_dynamic",
        state=(p_x, p_y, theta, v, omega),
        inputs=(F, tau),
        dynamics=(v * sp.cos(theta), v * sp.sin(theta), omega, F / m, tau / J),
        flat_output=(p_x, p_y),
        parameters=(r, d, m, J, tau_max),
        prolongations=(Prolongation(input=F, state=f, derivative=f_dot),),
        actuators=Actuators(
            inputs=(tau_R, tau_L),
            plant_inputs={F: (tau_R + tau_L) / r, tau: d * (tau_R - tau_L) / (2 * r)},
        ),
        charts=(
            FlatChart("forward", signs={v: 1},
                      state={v: speed, theta: sp.atan2(d1[1], d1[0]), omega: turn, f: m * along}),
            FlatChart("reverse", signs={v: -1},
                      state={v: -speed, theta: sp.atan2(-d1[1], -d1[0]), omega: turn, f: -m * along}),
        ),
        angles=(theta,),
        actuator_limits={tau_R: tau_max, tau_L: tau_max},
        # One factor for both torques keeps the direction of (F, tau).
        saturation="scale",
        # rho divides by v (det M = v / (m J)): keep |v| >= 2 cm/s.
        guard=SingularityGuard(v, 0.02, "m/s"),
    )


MODEL = PlantModel(
    name="ddwmr_dynamic",
    description="differential-drive wheeled mobile robot, dynamic (wheel torques in, axle midpoint out)",
    flat_plant=plant,
    parameters=(
        PlantParameter("wheel_radius", r, "m", (0.005, 1.0), "a wheel of a mobile robot, 5 mm to 1 m"),
        PlantParameter("track_width", d, "m", (0.02, 5.0), "the distance between the wheels, 2 cm to 5 m"),
        PlantParameter("mass", m, "kg", (0.01, 2000.0),
                       "a wheeled robot from a 10 g micro robot to a 2 t platform"),
        PlantParameter("yaw_inertia", J, "kg m^2", (1e-7, 5000.0),
                       "about m l^2 / 12 for a body of mass m and size l: 1e-7 for a 10 g, 1 cm micro robot "
                       "to 5000 for a 2 t, 5 m platform"),
        PlantParameter("torque_max", tau_max, "N m", (1e-4, 5000.0),
                       "a wheel-torque limit from a 0.1 mN m micro gear motor to a 5 kN m industrial drive",
                       kind="limit"),
    ),
    initial=(
        InitialValue("pose", (p_x, p_y, theta), "m, m, rad", required=True),
        InitialValue("speed", (v,), "m/s"),
        InitialValue("yaw_rate", (omega,), "rad/s"),
        InitialValue("force", (f,), "N"),
    ),
    command_names=COMMAND_NAMES,
)


def derivation() -> Derivation:
    """The dynamic DDWMR derivation, computed once per process."""
    return derive_model(MODEL)
