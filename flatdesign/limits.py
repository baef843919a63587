"""Every user-facing bound and default of flatdesign: the one home of each.

The library modules that check these values and the commands that show them
in ``--help`` both read them from here, so a bound is written once. This
module imports nothing but :mod:`math` and :mod:`dataclasses`: a command can
import it while it builds its parser without loading NumPy, SymPy or CasADi
(``flatdesign --help`` stays light).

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
>>> {s.key: s.within for s in SWEEP_SPREADS}["parameter_mismatch"]
(0.0, 0.9)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["MAX_REFERENCE_DERIVATIVE", "MAX_ORDER", "SAMPLE_TIME_RANGE",
           "BOUND_DEFAULT_INTERVALS", "BOUND_MAX_INTERVALS",
           "PLAN_MARGIN_RANGE", "PLAN_DEFAULT_MARGIN", "PLAN_DEFAULT_INTERVALS", "PLAN_MAX_INTERVALS",
           "SWEEP_DEFAULT_RUNS", "SWEEP_DEFAULT_SEED", "MAX_RUNS", "SEED_MAX", "MAX_WORKERS", "MAX_BATCH_FLAG",
           "Spread", "SWEEP_SPREADS", "DEFAULT_POSITION_NOISE_M", "DEFAULT_ANGLE_NOISE_RAD"]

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


@dataclass(frozen=True)
class Spread:
    """One random spread of a sweep: a row of :data:`SWEEP_SPREADS`.

    Everything about a spread is here; :mod:`flatdesign.simulation.sweeps.spec`
    generates from the rows the design file's ``[sweep]`` table
    (``SweepSpreads``), the sweep's ``SweepSpec``, the flags of ``flatdesign
    sweep`` and both sides of the batch kernel's C job struct.

    Parameters
    ----------
    key : str
        Its name in a ``[sweep]`` table, in ``SweepSpec`` and in a sweep's ``spec``.
    unit : str
        Its unit, in messages.
    within : tuple
        ``(low, high)``: the plausible values, both included.
    reason : str
        Why, in the message of a value outside ``within``.
    default : float or None
        ``SweepSpec``'s value when neither the design nor a flag sets it (``None``: ``unset`` says what then).
    size : str
        ``"one"`` (a number), ``"per_state"`` (one number per plant state) or ``"per_channel"``
        (one number, or one per flat-output channel).
    flag, metavar, help : str
        Its option of ``flatdesign sweep``: the flag, the placeholder and the help (also its documentation).
    summary : str
        How a sweep's text shows it (``{}``: the value).
    unset : str
        What a run uses where the value is ``None``.
    job_field : str or None
        The ``double`` of the kernel's job struct ``fd_job`` that carries it to the kernel; ``None`` where
        it reaches the kernel otherwise (a vector of the job, or the number of samples).
    """

    key: str
    unit: str
    within: tuple
    reason: str
    default: float | None
    size: str
    flag: str
    metavar: str
    help: str
    summary: str
    unset: str = ""
    job_field: str | None = None


#: The spreads of a sweep, in the order of ``SweepSpec``'s fields: a new spread is one row here.
SWEEP_SPREADS = (
    Spread("position_offset_m", "m", (0.0, 100.0), "an initial offset beyond 100 m is another scenario, not a spread",
           0.3, "one", "--position-offset", "M", "radius of the initial position offsets (m)", "position {} m",
           job_field="position_offset"),
    Spread("heading_offset_rad", "rad", (0.0, math.pi), "beyond pi rad an angle offset wraps around; degrees?",
           0.5, "one", "--heading-offset", "RAD", "half-width of the initial angle offsets (rad)", "angles {} rad",
           job_field="heading_offset"),
    Spread("parameter_mismatch", "", (0.0, 0.9), "a relative mismatch of 90 % or more leaves no plant to speak of",
           0.1, "one", "--parameter-mismatch", "F", "relative half-width of the plant parameters (0.1 = 10 %)",
           "parameters +-{}", job_field="mismatch"),
    Spread("noise_std", "state units", (0.0, 100.0),
           "a measurement noise beyond 100 state units (m, rad, m/s) is not a measurement",
           None, "per_state", "--noise-std", "S", "measurement noise per plant state, used if the design has none",
           "noise {}", unset="DEFAULT_POSITION_NOISE_M on the flat-output components, DEFAULT_ANGLE_NOISE_RAD on "
                             "the angles, 0 on the other states"),
    Spread("disturbance_std", "command units", (0.0, 1e3), "a disturbance beyond 1000 command units is not physical",
           0.02, "per_channel", "--disturbance-std", "S",
           "command disturbance (one, or one per channel), used if the design has none", "disturbance {}"),
    Spread("duration", "s", (1e-5, 1e7), "a run between 10 us and 10^7 s (about 4 months)",
           None, "one", "--duration", "S", "simulated seconds per run (default: the design's)",
           "duration {} s", unset="the design's duration"),
)
#: Default measurement noise of a sweep when the design has none: on the flat-output
#: components (m) and on the angles (rad); other states are measured exactly.
DEFAULT_POSITION_NOISE_M = 0.002
DEFAULT_ANGLE_NOISE_RAD = 0.005
