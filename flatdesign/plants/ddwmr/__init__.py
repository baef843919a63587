"""The differential-drive wheeled mobile robot (DDWMR): the first flat plant.

:mod:`~flatdesign.plants.ddwmr.description` holds its symbols and its
:class:`~flatdesign.symbolic.plant.FlatPlant`, :mod:`~flatdesign.plants.ddwmr.model`
its :class:`~flatdesign.symbolic.plant.PlantModel` (``MODEL``), C API and minimum
time, :mod:`~flatdesign.plants.ddwmr.article` the article's formulas checked
against the derivation and :mod:`~flatdesign.plants.ddwmr.baselines` the
baseline tracking controllers it is compared with. The names below are the
plant's face: ``from flatdesign.plants import ddwmr`` gives them all.
"""

from flatdesign.plants.ddwmr.description import (
    COMMAND_NAMES,
    a_t,
    d,
    h,
    omega,
    p_x,
    p_y,
    plant,
    r,
    theta,
    u,
    v,
    w_L,
    w_max,
    w_R,
)
from flatdesign.plants.ddwmr.model import MODEL, analytic_min_time, c_api, controller_config, derivation, flat_map

__all__ = ["COMMAND_NAMES", "MODEL", "a_t", "analytic_min_time", "c_api", "controller_config", "d", "derivation",
           "flat_map", "h", "omega", "p_x", "p_y", "plant", "r", "theta", "u", "v", "w_L", "w_R", "w_max"]
