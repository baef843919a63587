"""The DDWMR as the pipeline uses it: its :class:`PlantModel`, C API, minimum time and flat maps.

The symbols and the symbolic description are :mod:`flatdesign.plants.ddwmr.description`;
the comparison with the article's own formulas is :mod:`flatdesign.plants.ddwmr.article`.
"""

from __future__ import annotations

import math

import numpy as np

from flatdesign.plants.ddwmr.description import COMMAND_NAMES, d, p_x, p_y, plant, r, theta, u, w_max
from flatdesign.symbolic.derivation import Derivation, derive_model
from flatdesign.symbolic.plant import InitialValue, PlantExtras, PlantModel, PlantParameter


def _angle_between(a, b):
    """Distance of two headings on the circle, in [0, pi]."""
    return abs(math.remainder(a - b, 2 * math.pi))


def analytic_min_time(design):
    """The DDWMR's minimum catch-up time when a spin-straight-spin path attains the effort bound.

    The wheel limit is ``|v|/V + |omega|/Omega <= 1`` with ``V = r w_max`` and
    ``Omega = 2 r w_max / d``, so reaching ``p_d(T)`` with the reference's
    heading needs ``T >= D(T)/V + |theta_d(T) - theta_0|/Omega`` (``D``: the
    distance, the heading difference taken on the circle): a lower bound
    ``T_lb``. Spinning to the bearing of the target (or its opposite,
    driving backwards), driving straight at full speed and spinning to
    ``theta_d(T)`` takes ``D/V + (|beta - theta_0| + |theta_d - beta|)/Omega``,
    achievable (then waiting), giving ``T_ach``. Where the bearing lies
    between the two headings they coincide and ``T* = T_lb = T_ach`` exactly.
    The speed at ``T`` is no constraint: the wheels can jump.

    Returns ``{"min_time_s", "lower_bound_s", "exact", "note", "path"}``
    (``path``: ``[(wheels, duration), ...]``, a start for the optimizer) or
    ``None`` when the reference is never reached within the design's duration.
    """
    v = design.plant.values
    r, d, w_max = v["wheel_radius"], v["track_width"], v["wheel_speed_max"]
    V, Om = r * w_max, 2 * r * w_max / d
    x0, y0, th0 = design.initial.plant_state()
    s = design.direction

    def parts(T):
        jet = design.reference.jet([T], 1)[0]
        (px, py), (vx, vy) = jet[0], jet[1]
        th_T = math.atan2(s * vy, s * vx)
        D = math.hypot(px - x0, py - y0)
        lower = D / V + _angle_between(th_T, th0) / Om
        if D == 0.0:
            return lower, lower, th_T, th_T, 1.0
        beta = math.atan2(py - y0, px - x0)
        options = [(_angle_between(b, th0) + _angle_between(th_T, b), b, sign)
                   for b, sign in ((beta, 1.0), (beta + math.pi, -1.0))]
        turn, b, sign = min(options)
        return lower, D / V + turn / Om, th_T, b, sign

    def first_catch(which):
        grid = np.linspace(0.0, design.duration, 4001)
        vals = [parts(T)[which] - T for T in grid]
        k = next((i for i, g in enumerate(vals) if g <= 0), None)
        if k is None:
            return None
        if k == 0:
            return 0.0
        lo, hi = grid[k - 1], grid[k]
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if parts(mid)[which] - mid <= 0 else (mid, hi)
            if hi - lo < 1e-13:
                break
        return hi

    T_lb, T_ach = first_catch(0), first_catch(1)
    if T_ach is None:
        return None
    exact = T_lb is not None and abs(T_ach - T_lb) <= 1e-9
    _, ach, th_T, beta, sign = parts(T_ach)
    spin = lambda a, b: (np.array([w_max, -w_max]) * math.copysign(1.0, math.remainder(b - a, 2 * math.pi)),  # noqa: E731
                         _angle_between(b, a) / Om)
    D = math.hypot(*(design.reference.jet([T_ach], 0)[0][0] - (x0, y0)))
    path = [spin(th0, beta), (np.array([w_max, w_max]) * sign, D / V), spin(beta, th_T),
            (np.zeros(2), max(T_ach - ach, 0.0))]
    note = ("spin-straight-spin attains the effort bound |v|/V + |omega|/Omega <= 1: T* is exact" if exact else
            "the bearing is not between the two headings: T* lies between the effort bound and the "
            "spin-straight-spin time")
    return {"min_time_s": float(T_ach), "lower_bound_s": float(T_lb if T_lb is not None else T_ach),
            "exact": bool(exact), "note": note, "path": path}


_C_DECLARATIONS = """
/* The DDWMR's own API, unchanged since the first export: the generic functions above with the
 * robot's names (pose = x, wheel = act, initial_speed = zeta[0] = u). */
#define FD_WHEEL_RADIUS     {r} /* m */
#define FD_TRACK_WIDTH      {d} /* m */
#define FD_WHEEL_SPEED_MAX  {w_max} /* rad/s */
#define FD_U_MIN            {u_min} /* m/s, zero-speed guard of the inner loop */
#define FD_U_MAX            {u_max} /* m/s, rim speed r * w_max: |u| never exceeds it */

/* Reset the controller. initial_speed (m/s) is the robot's current speed:
 * 0 starts from rest, a negative value drives in reverse. A NaN or Inf
 * initial_speed is treated as 0, and one beyond the rim speed FD_U_MAX is
 * clamped to it, so the controller always recovers. */
void fd_init(fd_state *s, fd_real initial_speed);

/* One sample. pose = measured (x, y, theta) in m, m, rad; ref = desired
 * (p_dx, p_dy, p_dx', p_dy', p_dx'', p_dy'') at this sample; wheel receives
 * (w_R, w_L) in rad/s with theta' = r (w_R - w_L) / d.
 * Returns FD_OK, a mask of FD_SATURATED | FD_SINGULAR, or FD_BAD_INPUT; on
 * FD_BAD_INPUT the wheels are set to (0, 0) and the state is left unchanged,
 * so the next valid sample continues as if the bad one had never been given.
 * FD_BAD_INPUT means NaN or Inf in an input, or a finite input so large that
 * the command overflows: |a_x|, |a_y|, |a_t|, |omega| or a commanded wheel
 * speed reaches 1e30 (e.g. p_d'' = 1e308 or a pose of 1e308), or a measured
 * position that jumped further since the last accepted one than the robot can
 * move (an outlier). On an outlier only the counter s->age advances, so that a
 * position that stays there is accepted once the robot could have got there. */
int fd_step(fd_state *s, const fd_real pose[3], const fd_real ref[6], fd_real wheel[2]);

/* fd_step with the additive acceleration disturbance n = (n_x, n_y) of the
 * article's Fig. 12 (m/s^2) entering the outer-loop command. Meant for
 * simulation and disturbance-injection tests; fd_step passes (0, 0).
 * A non-finite disturbance gives FD_BAD_INPUT like pose and ref. */
int fd_step_disturbed(fd_state *s, const fd_real pose[3], const fd_real ref[6],
                      const fd_real disturbance[2], fd_real wheel[2]);
"""

_C_DEFINITIONS = """
/* The DDWMR's own API (see flatdesign_controller.h). */
void fd_init(fd_state *s, fd_real initial_speed)
{
    fd_init_state(s, &initial_speed);
}

int fd_step_disturbed(fd_state *s, const fd_real pose[3], const fd_real ref[6],
                      const fd_real disturbance[2], fd_real wheel[2])
{
    return fd_step_plant_disturbed(s, pose, ref, disturbance, wheel);
}

int fd_step(fd_state *s, const fd_real pose[3], const fd_real ref[6], fd_real wheel[2])
{
    return fd_step_plant(s, pose, ref, wheel);
}
"""


def c_api(ctx) -> dict:
    """The DDWMR's C API on top of the generic one (its ``PlantExtras.c_api``, see :mod:`flatdesign.export.c_api`).

    Keeps what exports have always offered: ``fd_init(s, initial_speed)``,
    ``fd_step(s, pose, ref, wheel)``, ``fd_step_disturbed`` and the macros
    ``FD_WHEEL_RADIUS``, ``FD_TRACK_WIDTH``, ``FD_WHEEL_SPEED_MAX``, ``FD_U_MIN``,
    ``FD_U_MAX``; the state members ``u`` and ``xi`` and the remaining macros come from
    the generic layout itself.
    """
    values = ctx.parameters
    lit = ctx.literal
    text = _C_DECLARATIONS.format(r=lit(values["wheel_radius"]), d=lit(values["track_width"]),
                                  w_max=lit(values["wheel_speed_max"]), u_min=lit(ctx.guard_floor),
                                  u_max=lit(ctx.carried_bound("u")))
    return {"declarations": text, "definitions": _C_DEFINITIONS}


def _article_checks(derivation):
    from flatdesign.plants.ddwmr import article  # its proofs only when ``derive`` asks
    return article.checks(derivation)


MODEL = PlantModel(
    name="ddwmr",
    description="differential-drive wheeled mobile robot, kinematic (wheel speeds in, axle midpoint out)",
    flat_plant=plant,
    parameters=(
        PlantParameter("wheel_radius", r, "m", (0.005, 1.0), "a wheel of a mobile robot, 5 mm to 1 m"),
        PlantParameter("track_width", d, "m", (0.02, 5.0), "the distance between the wheels, 2 cm to 5 m"),
        PlantParameter("wheel_speed_max", w_max, "rad/s", (0.01, 1000.0),
                       "a wheel-speed limit of 0.01 to 1000 rad/s (about 0.002 to 10^4 rpm)", kind="limit"),
    ),
    initial=(
        InitialValue("pose", (p_x, p_y, theta), "m, m, rad", required=True),
        InitialValue("speed", (u,), "m/s"),
    ),
    command_names=COMMAND_NAMES,
    extras=PlantExtras(
        article_checks=_article_checks,
        # What the article reports for its own run (Figs. 15-17), shown beside the designs.
        reported={"source": "article", "max_error_m": "0.28", "settling_time_s": "~120",
                  "steady_state_mean_error_m": "< 0.01"},
        analytic_min_time=analytic_min_time,
        # The DDWMR's C API (fd_init, fd_step, FD_WHEEL_RADIUS, ...) on top of the generic export.
        c_api=c_api,
        # |p'| = |u| <= r w_max: the plausibility check's speed bound.
        flat_speed_bound=lambda values: values["wheel_radius"] * values["wheel_speed_max"],
        # Designs written before plants had names: [robot] holds the DDWMR's parameters.
        legacy_tables={"robot": ("wheel_radius", "track_width", "wheel_speed_max")}),
)


def derivation() -> Derivation:
    """The DDWMR derivation, computed once per process."""
    return derive_model(MODEL)


def controller_config(wheel_radius, track_width, wheel_speed_max, outer, u_min=None, direction=1, **kwargs):
    """A :class:`~flatdesign.control.controller.ControllerConfig` of the DDWMR from its three numbers.

    ``u_min`` is the zero-speed guard's floor (default the plant's, 0.02 m/s);
    the plausibility check's speed bound is the rim speed ``r w_max``.

    Examples
    --------
    >>> from flatdesign.control.outer_loop import discretize, pd_loop
    >>> controller_config(0.033, 0.16, 6.67, discretize(pd_loop(9.0, 6.0), 0.01)).state_size
    4
    """
    from flatdesign.control.controller import ControllerConfig  # CasADi: only the simulation's extras; ``derive`` needs none
    kwargs.setdefault("flat_speed_bound", wheel_radius * wheel_speed_max)
    return ControllerConfig(MODEL, (wheel_radius, track_width, wheel_speed_max), outer, guard_floor=u_min,
                            direction=direction, **kwargs)


def flat_map(p_dot, p_ddot, r, d, direction=1) -> dict:
    """The flat maps with the article's zero-speed convention: ``theta, u, a_t, omega`` (N,), ``wheels`` (N, 2).

    Where the flat velocity vanishes the maps are singular; the article sets
    ``T(0, a) = 0`` and ``Omega(0, a) = 0`` there (its eqs. 30 and 34): then
    ``a_t = omega = 0`` and the wheels stop. The generic feedforward
    (:meth:`flatdesign.control.inner_loop.InnerLoop.feedforward`) reports such
    points as not finite instead, so that feasibility checks can flag them.
    """
    from flatdesign.control.inner_loop import inner_loop  # CasADi: only the simulation's extras; ``derive`` needs none
    loop = inner_loop(MODEL)
    p_dot, p_ddot = np.atleast_2d(np.asarray(p_dot, float)), np.atleast_2d(np.asarray(p_ddot, float))
    jet = np.hstack([np.zeros_like(p_dot), p_dot, p_ddot])
    chart = "forward" if direction == 1 else "reverse"
    ff = loop.feedforward(jet, [r, d, 1.0], chart)
    moving = np.hypot(p_dot[:, 0], p_dot[:, 1]) > 0
    out = {"theta": ff["x"][:, 2], "u": ff["zeta"][:, 0], "a_t": np.where(moving, ff["w"][:, 0], 0.0),
           "omega": np.where(moving, ff["w"][:, 1], 0.0), "wheels": np.where(moving[:, None], ff["act"], 0.0)}
    return out
