"""Closed-loop simulation: default and paper metrics vs the article and the targets, and wall time.

Candidate: :func:`flatdesign.simulation.simulator.simulate` (one CasADi mapaccum of
controller step + plant step: the exact held-input flow). Baseline: a plain loop calling the same
controller step per sample and integrating model B with ``solve_ivp``
between samples (wheels held), measured in the same run.
"""

import dataclasses
import sys
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _harness import compare, report  # noqa: E402

from flatdesign.control.controller import SampledController  # noqa: E402
from flatdesign.simulation.design import load_design  # noqa: E402
from flatdesign.simulation.metrics import simulation_metrics  # noqa: E402
from flatdesign.simulation.simulator import simulate  # noqa: E402

ARTICLE = {"max_error_m": 0.28, "max_error_x_m": 0.22, "max_error_y_m": 0.25, "settling_time_s": 120.0,
           "steady_state_mean_error_m": "< 0.01"}
TARGETS = {"max_error_m": "<= 0.31", "settling_time_s": "<= 10", "steady_state_mean_error_m": "<= 1e-4"}


def solve_ivp_loop(design):
    f = design.inner.actuated_dynamics  # model B
    params = design.plant.vector
    ctl = SampledController(design.controller_config())
    ctl.reset(design.initial.speed)
    t = design.sample_times()
    ref = design.reference.evaluate(t)
    x = np.array(design.initial.pose)
    Ts = design.controller.sample_time
    for k in range(t.size):
        w, _ = ctl.step(x, ref[k], (0.0, 0.0))
        x = solve_ivp(lambda _t, z, w=w: np.array(f(z, w, params)).reshape(-1), (0, Ts), x, rtol=1e-8).y[:, -1]
    return x


def main():
    figures = {}
    for name in ("default", "paper"):
        d = load_design(name)
        m = simulation_metrics(simulate(d))
        cert = d.controller.certificate
        for key in ("max_error_m", "settling_time_s", "steady_state_mean_error_m", "saturated_fraction"):
            figures[f"{name}.{key}"] = round(m[key], 6)
        figures[f"{name}.max_error_x_m"], figures[f"{name}.max_error_y_m"] = (round(v, 6) for v in
                                                                            m["max_error_per_channel_m"])
        figures[f"{name}.max_wheel_speed_rad_s"] = round(max(m["peak_actuators"]), 6)
        figures[f"{name}.criterion1"] = cert.criterion1
        figures[f"{name}.criterion2"] = cert.criterion2
        figures[f"{name}.gains"] = (f"{d.controller.type} kp={d.controller.kp} kd={d.controller.kd}"
                                    + (f" ki={d.controller.ki}" if d.controller.type == "pid" else ""))
    for key, value in ARTICLE.items():
        figures[f"article.{key}"] = value
    for key, value in TARGETS.items():
        figures[f"default_target.{key}"] = value
    d = load_design("default")
    short = dataclasses.replace(d, duration=20.0)  # the solve_ivp loop is slow: time 20 s of simulation
    simulate(short)
    cand, base = compare(lambda: simulate(short), lambda: solve_ivp_loop(short), repeat=3)
    figures["wall_time_20s_sim.simulate_s"] = round(cand, 4)
    figures["wall_time_20s_sim.solve_ivp_loop_s"] = round(base, 4)
    figures["speedup"] = round(base / cand, 1)
    figures["wall_time_300s_default.simulate_s"] = round(compare(lambda: simulate(d), lambda: None, repeat=3)[0], 3)
    report("bench_simulate", figures)


if __name__ == "__main__":
    main()
