"""The dynamic DDWMR model: the article's "further work", through the same pipeline.

State ``(p_x, p_y, theta, v, omega)``, inputs the traction force ``F`` and the
yaw torque ``tau``: ``v' = F / m`` and ``omega' = tau / J``. The flat output is
again the axle midpoint. One Class I prolongation, of the force (``f' = f_dot``),
makes it static-feedback linearizable with relative degrees (3, 3): the
linearized plant is two chains of three integrators, ``p''' = a``.

This module only *describes* the plant; :func:`flatdesign.symbolic.derivation.derive`
and :mod:`flatdesign.symbolic.proofs` do the rest unchanged, which is the test that the
pipeline is model-agnostic.
"""

from __future__ import annotations

import sympy as sp

from flatdesign.symbolic.derivation import Derivation, derive
from flatdesign.symbolic.plant import FlatChart, FlatPlant, Prolongation, jet_symbol

p_x, p_y = sp.symbols("p_x p_y", real=True)
theta, v, omega = sp.symbols("theta v omega", real=True)
F, tau, f, f_dot = sp.symbols("F tau f f_dot", real=True)
m, J = sp.symbols("m J", positive=True)

COMMAND_NAMES = ("j_x", "j_y")


def plant() -> FlatPlant:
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
        parameters=(m, J),
        prolongations=(Prolongation(input=F, state=f, derivative=f_dot),),
        charts=(
            FlatChart("forward", signs={v: 1},
                      state={v: speed, theta: sp.atan2(d1[1], d1[0]), omega: turn, f: m * along}),
            FlatChart("reverse", signs={v: -1},
                      state={v: -speed, theta: sp.atan2(-d1[1], -d1[0]), omega: turn, f: -m * along}),
        ),
        angles=(theta,),
    )


_DERIVATION = []


def derivation() -> Derivation:
    if not _DERIVATION:
        _DERIVATION.append(derive(plant(), COMMAND_NAMES))
    return _DERIVATION[0]
