"""Software in the loop (issues 5 and 12): the compiled C controller in the simulator.

* the double build reproduces the Python/CasADi closed loop to 1e-9 m, for every
  built-in design of every plant over its full duration, and for DDWMR scenarios
  with a PD (FD_OUTER_ORDER 0) and a PID (FD_OUTER_ORDER 1) outer loop, driving
  backwards, from rest, saturating and on a lemniscate;
* the float build tracks the double build within FLOAT_TOLERANCE;
* a sanitizer build replays the same controller inputs cleanly and returns
  the same wheel speeds, and checks the bad-input and reentrancy contracts.

Float tolerance: single precision has eps = 6e-8, so poses of a few metres are
quantized to ~2e-7 m and headings to ~1e-6 rad at the controller input. The
loop is exponentially stable (the error dynamics ``e'' = G e`` have their
poles in the open left half-plane), so such perturbations are forgotten
rather than accumulated: the trajectory difference stays a small multiple of
the input quantization (measured ~1e-6 m). The stated bound, 1e-4 m, keeps
two orders of magnitude of headroom and is still 100x below the paper's
steady-state accuracy (1e-2 m).
"""

from __future__ import annotations

import dataclasses
import math
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from export_helpers import BUILTIN

from flatdesign.export.c_export import export_c
from flatdesign.export.c_runtime import FD_BAD_INPUT, FD_SATURATED, FD_SINGULAR, CController
from flatdesign.simulation.design import load_design
from flatdesign.simulation.references import Lemniscate
from flatdesign.simulation.simulator import simulate

HERE = Path(__file__).resolve().parent
SIL_TOLERANCE = 1e-9      # m
FLOAT_TOLERANCE = 1e-4    # m, see the module docstring
SANITIZE = ["-fsanitize=address,undefined,float-divide-by-zero", "-fno-sanitize-recover=all",
            "-fno-omit-frame-pointer", "-g", "-O1"]

pytestmark = pytest.mark.skipif(not shutil.which("cc"), reason="no C compiler")


def _with(design, duration, **changes):
    return dataclasses.replace(design, duration=duration, **changes)


def pd_controller(base):
    """An explicit PD outer loop (the built-in ``default`` is a PID since its redesign)."""
    return dataclasses.replace(base.controller, type="pd", kp=9.0, kd=6.0, ki=0.0)


def _scenarios():
    base = load_design("default")          # built-in: PID, kp=27, ki=27, kd=9
    ctl = base.controller
    pd = pd_controller(base)
    slow_pid = dataclasses.replace(ctl, type="pid", kp=2.0, ki=0.5, kd=3.0)
    reverse_initial = base.initial.replace(speed=-0.1, pose=(1.7, -0.2, -math.pi / 2))
    return {
        "forward": _with(base, 40.0),
        "forward_pd": _with(base, 40.0, controller=pd),
        "slow_pid": _with(base, 40.0, controller=slow_pid),
        # driving backwards: the robot faces against the path, u < 0
        "reverse": _with(base, 40.0, controller=dataclasses.replace(ctl, direction=-1),
                         initial=reverse_initial),
        "reverse_pd": _with(base, 40.0, controller=dataclasses.replace(pd, direction=-1),
                            initial=reverse_initial),
        "from_rest": _with(base, 30.0, initial=base.initial.replace(speed=0.0)),
        # far off the path with stiff gains: both wheels hit the limit first
        "saturating_start": _with(base, 30.0, controller=dataclasses.replace(slow_pid, kp=8.0, kd=6.0),
                                  initial=base.initial.replace(pose=(2.2, -0.8, 0.0),
                                                              speed=0.0)),
        "saturating_start_pd": _with(base, 30.0, controller=pd,
                                     initial=base.initial.replace(pose=(2.2, -0.8, 0.0),
                                                                 speed=0.0)),
        "lemniscate": _with(base, 60.0, reference=Lemniscate(size=1.0, period=40.0),
                            initial=base.initial.replace(pose=(0.1, -0.1, 0.5), speed=0.1)),
        # a strictly proper G_p (Dd = 0): a NaN in the reference reaches the outer-loop state but
        # not the command, so only the step's own check of every input keeps it out (issue 10)
        "strictly_proper": _with(base, 40.0, controller=dataclasses.replace(
            ctl, type="tf", expr="-(4*s + 1)/(s**2 + 4*s + 6)")),
        # every built-in design of every plant, its own scenario
        **{f"builtin_{name}": load_design(name) for name in BUILTIN},
    }


SCENARIOS = _scenarios()


class _LazyRuns(dict):
    """Python (fast mapaccum path) runs, simulated on first use by each worker."""

    def __missing__(self, name):
        self[name] = simulate(SCENARIOS[name])
        return self[name]


@pytest.fixture(scope="module")
def python_runs():
    return _LazyRuns()


def test_scenarios_cover_pd_and_pid_and_the_full_duration():
    outer = SCENARIOS["strictly_proper"].controller.discrete
    assert outer.Dd[0, 0] == 0.0 and outer.n_states == 2  # the NaN-in-the-reference case of issue 10
    orders = {name: d.controller_config().outer_order for name, d in SCENARIOS.items()}
    assert orders["forward_pd"] == orders["reverse_pd"] == orders["saturating_start_pd"] == 0
    assert orders["forward"] == orders["builtin_default"] == orders["reverse"] == 1
    assert SCENARIOS["builtin_default"].duration == 300.0
    assert SCENARIOS["builtin_default"].sample_times().size == 30001


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_c_controller_reproduces_python_trajectory(name, python_runs):
    design = SCENARIOS[name]
    py = python_runs[name]
    c = simulate(design, controller=CController(design))
    assert np.max(np.abs(c.state - py.state)) <= SIL_TOLERANCE
    assert np.max(np.abs(c.actuators - py.actuators) / py.actuator_limits) <= 1e-9
    assert np.array_equal(c.flags, py.flags)
    if name == "saturating_start":
        assert py.flags[:, 0].any() and py.flags[:, 1].any() and not py.flags[-1000:, 0].any()
    if name == "from_rest":
        assert py.flags[0, 1]  # starts inside the zero-speed guard
    if name.startswith("reverse"):
        assert np.all(py.prolongation[1:, 0] < 0)
    if name == "builtin_default":
        assert py.t[-1] == pytest.approx(300.0) and np.max(np.abs(py.error[-1000:])) < 1e-3
    if name.startswith("builtin_"):
        assert py.t[-1] == pytest.approx(design.duration)


@pytest.mark.parametrize("name", ["forward", "forward_pd", "saturating_start", "lemniscate",
                                  *(f"builtin_{n}" for n in BUILTIN)])
def test_float_build_tracks_double_build(name, python_runs):
    design = SCENARIOS[name]
    # the first 100 s at most (the transient and a long steady state): a per-sample Python loop
    short = _with(design, min(design.duration, 100.0))
    single = simulate(short, controller=CController(design, use_float=True))
    diff = np.max(np.abs(single.error - python_runs[name].error[:single.t.size]))
    assert diff <= FLOAT_TOLERANCE, diff


# --------------------------------------------------------------------------- sanitizer replay

@pytest.fixture(scope="module")
def sanitized_replay(tmp_path_factory):
    """The replay harness built with ASan + UBSan, one binary per scenario design."""
    root = tmp_path_factory.mktemp("sanitize")
    probe = root / "probe.c"
    probe.write_text("int main(void) { return 0; }\n")
    ok = subprocess.run(["cc", *SANITIZE, str(probe), "-o", str(root / "probe")], capture_output=True)
    if ok.returncode != 0 or subprocess.run([str(root / "probe")], capture_output=True).returncode != 0:
        pytest.skip("sanitizer runtime (libasan/libubsan) not available")
    binaries = {}

    def build(name):
        if name not in binaries:
            d = root / name
            export_c(SCENARIOS[name], d, allow_uncertified=True, allow_infeasible=True)
            exe = root / f"replay_{name}"
            cmd = ["cc", "-std=c99", *SANITIZE, f"-I{d}", str(HERE / "c" / "replay.c"),
                   *map(str, sorted(d.glob("*.c"))), "-lm", "-o", str(exe)]
            subprocess.run(cmd, check=True)
            binaries[name] = exe
        return binaries[name]
    return build


def _replay(binary, zeta0, rows):
    lines = [" ".join([str(len(rows)), *(repr(float(z)) for z in np.atleast_1d(zeta0))])]
    lines += [" ".join(f"{v:.17g}" for v in row) for row in rows]
    env = {"ASAN_OPTIONS": "detect_leaks=0:abort_on_error=0", "UBSAN_OPTIONS": "print_stacktrace=1"}
    proc = subprocess.run([str(binary)], input="\n".join(lines) + "\n",
                          capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == 0 and "runtime error" not in proc.stderr, proc.stderr[-2000:]
    out = np.loadtxt(proc.stdout.splitlines(), ndmin=2)
    assert out.shape[0] == len(rows)
    return out


@pytest.mark.parametrize("name", ["forward_pd", "reverse", "reverse_pd", "from_rest", "saturating_start",
                                  "saturating_start_pd", "lemniscate", "strictly_proper",
                                  *(f"builtin_{n}" for n in BUILTIN)])
def test_sanitizer_replay_is_clean(name, python_runs, sanitized_replay):
    design = SCENARIOS[name]
    py = python_runs[name]
    dist = design.disturbance.samples(py.t, design.controller.sample_time)
    out = _replay(sanitized_replay(name), design.initial.prolongation(), np.column_stack([py.state, py.ref, dist]))
    n_act = py.actuators.shape[1]
    assert np.max(np.abs(out[:, :n_act] - py.actuators) / py.actuator_limits) <= 1e-12
    codes = py.flags[:, 0] * FD_SATURATED + py.flags[:, 1] * FD_SINGULAR
    assert np.array_equal(out[:, n_act].astype(int), codes)


@pytest.mark.parametrize("name", ["forward_pd", "forward"])
def test_sanitizer_replay_of_huge_finite_inputs(name, python_runs, sanitized_replay):
    """p_d'' = +-1e308 and pose = 1e308 overflow inside the step: FD_BAD_INPUT with wheels
    (0, 0), no UB (no division by zero either), and the state is left unchanged, so every
    other sample gives exactly what a replay without the wild samples gives, in C under
    the sanitizer and in the CasADi step alike."""
    design = SCENARIOS[name]
    py = python_runs[name]
    dist = design.disturbance.samples(py.t, design.controller.sample_time)
    clean = np.column_stack([py.state, py.ref, dist])
    wild_at = [1000, 2000, 2500]
    rows = np.insert(clean, wild_at, clean[wild_at], axis=0)  # extra rows, shifted by the earlier inserts
    wild = np.array(wild_at) + np.arange(len(wild_at))
    rows[wild[0], 7] = 1e308          # ref[4] = p_dx''
    rows[wild[1], 0:3] = 1e308        # pose
    rows[wild[2], 8] = -1e308         # ref[5] = p_dy''
    keep = np.ones(len(rows), bool)
    keep[wild] = False
    binary = sanitized_replay(name)
    out = _replay(binary, design.initial.prolongation(), rows)
    out_clean = _replay(binary, design.initial.prolongation(), clean)
    assert np.all(np.isfinite(out))
    assert np.array_equal(out[wild, 2].astype(int), [FD_BAD_INPUT] * 3)
    assert np.array_equal(out[wild, :2], np.zeros((3, 2)))
    assert np.array_equal(out[keep], out_clean)  # bit for bit: the wild samples left no trace
    cfg = design.controller_config()

    def casadi_replay(r):
        run = cfg.step_function.mapaccum("replay", len(r))
        res = run(cfg.initial_state(design.initial.speed), r[:, 0:3].T, r[:, 3:9].T, r[:, 9:11].T)
        _, wheels, flags, _, valid = (np.array(v).T for v in res)
        codes = np.where(valid[:, 0] > 0.5, flags[:, 0] * FD_SATURATED + flags[:, 1] * FD_SINGULAR,
                         FD_BAD_INPUT)
        return wheels, codes

    wheels, codes = casadi_replay(rows)
    wheels_clean, _ = casadi_replay(clean)
    assert np.array_equal(wheels[keep], wheels_clean) and np.array_equal(wheels[wild], np.zeros((3, 2)))
    assert np.max(np.abs(out[:, :2] - wheels)) <= 1e-12 * design.robot.wheel_speed_max
    assert np.array_equal(out[:, 2].astype(int), codes)
