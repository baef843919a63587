"""The differential-drive wheeled mobile robot (DDWMR): its symbols and its :class:`FlatPlant`.

Models (article, section 2.2):

* **Model A**, the unicycle: state ``(p_x, p_y, theta)``, input ``(v, omega)``,
  ``p_x' = v cos theta``, ``p_y' = v sin theta``, ``theta' = omega``.
* **Model B**, wheel speeds ``(w_R, w_L)`` in rad/s with wheel radius ``r`` and
  track width ``d``: ``v = r (w_R + w_L) / 2`` and ``theta' = r (w_R - w_L) / d``.
  This is the right-handed convention (a faster right wheel turns the robot
  counter-clockwise). **The article labels the wheels the other way round**: its
  eq. (12) reads ``omega = (v_L - v_R) / d`` and its eq. (16) gives
  ``phi_L' = (v + d omega / 2) / r``, which is our ``w_R``.
  :mod:`flatdesign.plants.ddwmr.article` proves this correspondence.
* **System Q**, the Class I prolongation of the speed: state
  ``(p_x, p_y, theta, u)`` with ``u' = a_t``, input ``(a_t, omega)``.

The flat output is the axle midpoint ``p = (p_x, p_y)``. Its inverse has two
charts: forward driving ``u > 0`` (the article's mu+, eq. 21) and reverse
driving ``u < 0`` (mu-, eq. 22). The numeric interface of the plant is
:mod:`flatdesign.plants.ddwmr.model`.
"""

from __future__ import annotations

import sympy as sp

from flatdesign.symbolic.plant import (
    Actuators,
    FlatChart,
    FlatPlant,
    HeldInputFlow,
    Prolongation,
    SingularityGuard,
    jet_symbol,
    planar_arc_flow,
)

# Symbols are module constants so that every consumer refers to the same objects.
p_x, p_y = sp.symbols("p_x p_y", real=True)
theta = sp.Symbol("theta", real=True)
v, omega = sp.symbols("v omega", real=True)
u = sp.Symbol("u", real=True)
a_t = sp.Symbol("a_t", real=True)
w_R, w_L = sp.symbols("w_R w_L", real=True)
r, d = sp.symbols("r d", positive=True)
w_max = sp.Symbol("w_max", positive=True)
h = sp.Symbol("h", positive=True)  # a held sample's length

COMMAND_NAMES = ("a_x", "a_y")


def plant() -> FlatPlant:
    """The DDWMR plant description (model A, prolonged to Q, actuated as model B)."""
    pxd, pyd = jet_symbol(p_x, 1), jet_symbol(p_y, 1)
    speed = sp.sqrt(pxd**2 + pyd**2)
    return FlatPlant(
        name="ddwmr",
        state=(p_x, p_y, theta),
        inputs=(v, omega),
        dynamics=(v * sp.cos(theta), v * sp.sin(theta), omega),
        flat_output=(p_x, p_y),
        parameters=(r, d, w_max),
        prolongations=(Prolongation(input=v, state=u, derivative=a_t),),
        actuators=Actuators(
            inputs=(w_R, w_L),
            plant_inputs={v: r * (w_R + w_L) / 2, omega: r * (w_R - w_L) / d},
        ),
        charts=(
            # mu+ (article eq. 21): heading along the velocity.
            FlatChart("forward", signs={u: 1}, state={u: speed, theta: sp.atan2(pyd, pxd)}),
            # mu- (article eq. 22): heading against the velocity. atan2(-y, -x)
            # equals the article's atan2(y, x) + pi modulo 2 pi and stays in (-pi, pi].
            FlatChart("reverse", signs={u: -1}, state={u: -speed, theta: sp.atan2(-pyd, -pxd)}),
        ),
        angles=(theta,),
        actuator_limits={w_R: w_max, w_L: w_max},
        # One factor for both wheels keeps the curvature omega / v of the command.
        saturation="scale",
        # rho divides by u (det M = u): keep |u| >= 2 cm/s.
        guard=SingularityGuard(u, 0.02, "m/s"),
        # Wheel speeds held over a sample: constant v and omega, an exact circular arc.
        held_flow=HeldInputFlow(h, planar_arc_flow((p_x, p_y), theta, v, omega, h)),
    )
