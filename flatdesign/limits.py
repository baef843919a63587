"""Every user-facing bound and default of flatdesign: the one home of each.

The library modules that check these values and the commands that show them
in ``--help`` both read them from here, so a bound is written once. This
module imports nothing but :mod:`math`: a command can import it while it
builds its parser without loading NumPy, SymPy or CasADi (``flatdesign
--help`` stays light).

Relative degree
---------------
The relative degree ``r`` of a flat-output channel (``y^(r) = v``) is an
integer in ``1..MAX_ORDER`` everywhere a user gives or meets one: a design's
``[controller]`` (through its plant), ``flatdesign check --order`` and the
outer-loop functions of :mod:`flatdesign.control.outer_loop`. ``MAX_ORDER``
is set by the references: a reference evaluates its derivatives
``y_d, ..., y_d^(k)`` up to :data:`MAX_REFERENCE_DERIVATIVE`, and the
deepest use of them, the minimum-time bound, needs ``k = r + 2``.

Examples
--------
>>> MAX_ORDER, MAX_REFERENCE_DERIVATIVE
(6, 8)
>>> SWEEP_RANGES["parameter_mismatch"][0]
(0.0, 0.9)
"""

from __future__ import annotations

import math

__all__ = ["MAX_REFERENCE_DERIVATIVE", "MAX_ORDER", "SAMPLE_TIME_RANGE",
           "BOUND_DEFAULT_INTERVALS", "BOUND_MAX_INTERVALS",
           "PLAN_MARGIN_RANGE", "PLAN_DEFAULT_MARGIN", "PLAN_DEFAULT_INTERVALS", "PLAN_MAX_INTERVALS",
           "SWEEP_DEFAULT_RUNS", "SWEEP_DEFAULT_SEED", "MAX_RUNS", "SEED_MAX", "MAX_WORKERS", "MAX_BATCH_FLAG",
           "SWEEP_RANGES", "SWEEP_DEFAULTS", "DEFAULT_POSITION_NOISE_M", "DEFAULT_ANGLE_NOISE_RAD"]

# --------------------------------------------------------------------------- relative degree

#: Highest derivative order ``k`` of a reference's jet ``y_d, ..., y_d^(k)``.
MAX_REFERENCE_DERIVATIVE = 8
#: Largest relative degree ``r`` of a channel: the minimum-time bound needs ``y_d^(r + 2)``.
MAX_ORDER = MAX_REFERENCE_DERIVATIVE - 2

# --------------------------------------------------------------------------- the controller

#: Sample time range (s) of a design's controller: (range, why).
SAMPLE_TIME_RANGE = ((1e-5, 10.0), "a digital controller runs between 100 kHz and 0.1 Hz")

# --------------------------------------------------------------------------- flatdesign bound

#: Piecewise-constant control intervals of the minimum-time problem by default.
BOUND_DEFAULT_INTERVALS = 60
#: Upper limit of those intervals (the NLP grows linearly; beyond this IPOPT takes minutes to hours).
BOUND_MAX_INTERVALS = 2000

# --------------------------------------------------------------------------- flatdesign plan

#: The feedback margin is a fraction in this open interval of each actuator limit.
PLAN_MARGIN_RANGE = (0.0, 1.0)
#: Fraction of each actuator limit left for the feedback by default.
PLAN_DEFAULT_MARGIN = 0.2
#: Knot intervals of the timing spline by default.
PLAN_DEFAULT_INTERVALS = 32
#: Most knot intervals of the timing spline (the NLP grows linearly with them).
PLAN_MAX_INTERVALS = 400

# --------------------------------------------------------------------------- flatdesign sweep

#: Runs of a sweep by default.
SWEEP_DEFAULT_RUNS = 1000
#: Master seed of a sweep by default.
SWEEP_DEFAULT_SEED = 0
#: Most runs in one sweep (``--runs``, a part file's ``runs_total``): the million-run sweeps a
#: cluster runs fit with room to spare; larger counts are refused before anything is allocated.
MAX_RUNS = 10**7
#: Largest seed (master or per-run noise/disturbance seed) a sweep accepts.
SEED_MAX = 2**63 - 1
#: Most threads ``--workers`` may ask for (the pool never needs more threads than cores).
MAX_WORKERS = 1024
#: Most runs ``--batch`` may put in one batch.
MAX_BATCH_FLAG = 4096

#: Plausible ranges of the spreads (a design's ``[sweep]`` table, ``flatdesign sweep``'s flags,
#: :class:`~flatdesign.simulation.monte_carlo.SweepSpec`): key -> (range, unit, why).
SWEEP_RANGES = {
    "position_offset_m": ((0.0, 100.0), "m", "an initial offset beyond 100 m is another scenario, not a spread"),
    "heading_offset_rad": ((0.0, math.pi), "rad", "beyond pi rad an angle offset wraps around; degrees?"),
    "parameter_mismatch": ((0.0, 0.9), "", "a relative mismatch of 90 % or more leaves no plant to speak of"),
    "noise_std": ((0.0, 100.0), "state units", "a measurement noise beyond 100 state units (m, rad, m/s) is "
                                               "not a measurement"),
    "disturbance_std": ((0.0, 1e3), "command units", "a disturbance beyond 1000 command units is not physical"),
    "duration": ((1e-5, 1e7), "s", "a run between 10 us and 10^7 s (about 4 months)"),
}
#: The spreads of a sweep whose design's ``[sweep]`` table and flags leave them unset (``None``:
#: ``noise_std`` from :data:`DEFAULT_POSITION_NOISE_M` and :data:`DEFAULT_ANGLE_NOISE_RAD`,
#: ``duration`` the design's).
SWEEP_DEFAULTS = {"position_offset_m": 0.3, "heading_offset_rad": 0.5, "parameter_mismatch": 0.1,
                  "noise_std": None, "disturbance_std": 0.02, "duration": None}
#: Default measurement noise of a sweep when the design has none: on the flat-output
#: components (m) and on the angles (rad); other states are measured exactly.
DEFAULT_POSITION_NOISE_M = 0.002
DEFAULT_ANGLE_NOISE_RAD = 0.005
