"""Region of attraction under saturation: from how far off does the design still settle?

Criteria 1 and 2 are linear: they say nothing about the actuator limits, and a
certified loop can diverge once the actuators saturate. This module estimates,
by simulation with the compiled kernel, the largest initial offset from which
*every* run of a grid settles (``|e| <= 0.01`` m at the end of the design's
duration, as :mod:`flatdesign.simulation.metrics` defines it).

The grid is a family of growing offsets, ``level`` from ``1 / levels`` to 1:
the initial position is moved by ``level * position_max`` from the design's
own start in ``bearings`` directions, and every angle of the plant state by
``-level * heading_max``, 0 and ``+level * heading_max``. The estimate is the
largest level below which every run settles (the first level with a failure
ends the scan): a grid estimate, not a proof; refine ``levels`` and
``bearings`` to tighten it.

Examples
--------
>>> from flatdesign.simulation.design import load_design
>>> region = region_of_attraction(load_design("default"), levels=3, bearings=4, duration=30.0)
>>> region.position_offset_m >= 0.0 and region.runs > 0
True
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from flatdesign.simulation.fast_kernel import FastKernel
from flatdesign.simulation.metrics import tracking_metrics
from flatdesign.validation import check_int, check_real

__all__ = ["RegionEstimate", "region_of_attraction"]


@dataclass(frozen=True)
class RegionEstimate:
    """Result of :func:`region_of_attraction`.

    ``position_offset_m`` and ``heading_offset_rad`` are the largest offsets
    (at the same level) from which every grid run settled; 0 when even the
    smallest level fails. ``first_failure`` describes the first run that did
    not settle (``None`` if all did), ``runs`` counts the runs simulated.
    """

    position_offset_m: float
    heading_offset_rad: float
    level: float
    levels: int
    bearings: int
    position_max_m: float
    heading_max_rad: float
    duration_s: float
    runs: int
    first_failure: dict | None

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def region_of_attraction(design, position_max: float = 1.0, heading_max: float = math.pi, levels: int = 10,
                         bearings: int = 8, duration: float | None = None, substeps: int | None = None) -> RegionEstimate:
    """Largest offset of the grid (see the module docstring) from which every run settles.

    Parameters
    ----------
    design : flatdesign.simulation.design.Design
    position_max : float
        Offset of the flat output's first two components at level 1 (m).
    heading_max : float
        Offset of every angle of the plant state at level 1 (rad).
    levels, bearings : int
        Grid size: offsets grow in ``levels`` steps, positions in ``bearings`` directions.
    duration : float, optional
        Seconds per run (default: the design's).
    substeps : int or None
        None (default): the plant's exact held-input flow when it declares one, else
        4 RK4 steps per sample; an integer: that many RK4 steps per sample.

    Returns
    -------
    RegionEstimate
    """
    position_max = check_real("position_max", position_max, "m", positive=True, within=(1e-6, 1e4),
                              reason="an offset between 1 um and 10 km")
    heading_max = check_real("heading_max", heading_max, "rad", nonnegative=True, within=(0.0, math.pi),
                             reason="a heading offset of at most pi")
    levels = check_int("levels", levels, 1, 100)
    bearings = check_int("bearings", bearings, 1, 64)
    if duration is not None:
        design = dataclasses.replace(design, duration=duration)
    loop = design.inner
    plant = loop.plant
    t = design.sample_times()
    ref = design.reference_vector(t)
    kernel = FastKernel(design.controller_config(), substeps)
    flat = [loop.plant_states.index(c) for c in loop.flat_output]
    angles = [i for i, s in enumerate(loop.plant_states) if s in set(plant.angles)]
    limits = loop.ranges(design.plant.vector)
    x0, zeta0 = design.initial.plant_state(), design.initial.prolongation()
    runs, passed, failure = 0, 0.0, None
    for j in range(1, levels + 1):
        level = j / levels
        for b in range(bearings):
            phi = 2 * math.pi * b / bearings
            for sign in ((-1.0, 0.0, 1.0) if angles and heading_max > 0 else (0.0,)):
                x = np.array(x0, dtype=float)
                x[flat[0]] += level * position_max * math.cos(phi)
                if len(flat) > 1:
                    x[flat[1]] += level * position_max * math.sin(phi)
                for i in angles:
                    x[i] += sign * level * heading_max
                out = kernel.run(ref, x, design.plant.vector, zeta0, record_inputs=True)
                runs += 1
                error = out.states[:t.size][:, flat] - ref[:, :len(flat)]
                settled = out.failed_at is None and tracking_metrics(
                    t, error, out.actuators, out.flags[:, 0] > 0.5, limits)["settled"]
                if not settled:
                    failure = {"level": level, "bearing_rad": phi, "heading_offset_rad": sign * level * heading_max,
                               "position_offset_m": level * position_max,
                               "final_error_m": float(np.linalg.norm(error[-1])) if out.failed_at is None
                               else math.inf}
                    return RegionEstimate(passed * position_max, passed * heading_max, passed, levels, bearings,
                                          position_max, heading_max, float(t[-1]), runs, failure)
        passed = level
    return RegionEstimate(passed * position_max, passed * heading_max, passed, levels, bearings, position_max,
                          heading_max, float(t[-1]), runs, None)
