"""Reference types of design files: exact jets, one source for NumPy and CasADi, continuity, bad input, end to end.

Each type writes its jet once (``jet_source``); the NumPy evaluation is the
CasADi function's own instruction list run by NumPy. That bridge is checked
operation by operation on hostile values against CasADi's virtual machine,
and every type's jet both ways (at segment boundaries and beyond the ends,
for many times at once and one at a time). Every type is checked on the
properties its docstring promises: the jet's derivatives are the
derivatives (central differences agree), the continuity order is what
``smoothness`` says (and no more for a composite path), rest ends are at
rest, periodic ones repeat. Then each type runs in closed loop on each
built-in plant.
"""

import dataclasses
import itertools
import json
import math
import pickle
import tomllib

import casadi as ca
import numpy as np
import pytest
from test_lane_codegen import _A as A
from test_lane_codegen import _B as B
from test_lane_codegen import EXPRESSIONS, HOSTILE

from flatdesign.cli import main
from flatdesign.errors import DesignFileError, ParameterError
from flatdesign.simulation.design import BUILTIN_DESIGNS, builtin_design_text, design_from_dict, load_design
from flatdesign.simulation.lane_codegen import operations
from flatdesign.simulation.references import (
    REFERENCE_TYPES,
    Circle,
    Composite,
    Lemniscate,
    Line,
    RestToRest,
    Spline,
    Waypoints,
    evaluation,
    reference_from_table,
)
from flatdesign.simulation.references.evaluation import NUMPY_OPS, NumpyFunction

#: jet and casadi_jet evaluate one expression by the same operations: agreement to rounding of the jet's scale.
AGREEMENT_RTOL = 1e-12
#: CasADi's derivative of the jet's expression and the jet's own next derivative: the same to rounding.
AD_RTOL = 1e-9
#: Central differences with step H agree with the exact next derivative to this (O(H^2) plus rounding / H).
H = 1e-5
FD_TOL = 1e-7
#: Left and right limits at a joint (EPS apart) of a derivative that is continuous there differ by O(EPS).
EPS = 1e-9
CONTINUITY_TOL = 1e-6
ORDER = 5  # checked orders: at least r + 1 = 4 for every built-in plant

HALF_PI = math.pi / 2
SQUARE = [{"type": "line", "length": 1.0}, {"type": "arc", "radius": 0.5, "angle": HALF_PI}] * 4
CASES = {
    "spline": Spline(points=[[0, 0], [1, 1], [2, 0], [3, 1]], times=[0, 5, 10, 15]),
    "spline periodic": Spline(points=[[0, 0], [1, 1], [2, 0], [0, 0]], times=[0, 5, 10, 16], periodic=True),
    "spline degree 7": Spline(points=[[0, 0], [1, 1], [2, 0.5]], times=[1, 6, 12], degree=7),
    "waypoints": Waypoints(points=[[0, 0], [1, 1], [2, 0], [3, 1]], speed=0.2),
    "waypoints two points": Waypoints(points=[[0, 0], [2, 1]], total_time=20.0),
    "waypoints periodic": Waypoints(points=[[0, 0], [1, 1], [2, 0]], speed=[0.2, 0.3, 0.25], periodic=True),
    "composite": Composite(speed=0.3, heading=0.3, segments=[{"type": "line", "length": 1.0},
                                                               {"type": "arc", "radius": 0.5, "angle": -HALF_PI},
                                                               {"type": "line", "length": 0.5}]),
    "composite periodic": Composite(speed=0.3, segments=SQUARE, periodic=True),
    "rest_to_rest": RestToRest(start=[0, 0], goal=[2, 1], move_time=10, start_time=1),
}
SMOOTH = {k: v for k, v in CASES.items() if not isinstance(v, Composite)}
#: One or more cases of every type of design files.
EVERY_TYPE = {"circle": Circle(radius=1.2, center=(0.5, -1.0), speed=0.3, phase=0.4),
              "circle cw": Circle(radius=0.8, speed=0.2, direction="cw"),
              "lemniscate": Lemniscate(size=2.0, period=40.0, center=(1.0, 1.0), phase=-0.3),
              "line": Line(start=(1.0, -2.0), heading=2.0, speed=0.4), **CASES}


def _breaks(ref):
    """Times where the piecewise definition changes (joints, knots, ends of a move, periodic wraps)."""
    if isinstance(ref, (Circle, Lemniscate, Line)):
        return [0.0]
    if isinstance(ref, Composite):
        return [row[0] for row in ref.__dict__["_rows"]] + [ref.total_duration, 2 * ref.total_duration]
    pieces = ref.__dict__["_piecewise"]
    out = list(pieces.breaks)
    timing = ref.__dict__.get("_timing")
    if timing is not None:
        out = list(timing.breaks)
    if getattr(ref, "periodic", False):
        out += [b + (pieces.breaks[-1] - pieces.breaks[0]) for b in out]
    return out


def _casadi_function(ref, order):
    t = ca.SX.sym("t")
    return ca.Function("ref", [t], [ref.casadi_jet(t, order)])


#: The operations the bridge runs, each as an expression that CasADi makes that operation (the lane tests' table).
OPERATIONS = {op: EXPRESSIONS[op] for op in NUMPY_OPS - {"OP_INPUT", "OP_OUTPUT", "OP_CONST"}}


def _bits(values):
    return np.asarray(values, dtype=float).view(np.int64)




@pytest.mark.parametrize("op", sorted(OPERATIONS))
def test_every_bridge_operation_is_casadis_bit_for_bit(op):
    f = ca.Function("f", [A, B], [OPERATIONS[op]], ["a", "b"], ["y"])
    assert op in operations(f)
    pairs = np.array(list(itertools.product(HOSTILE, HOSTILE)))
    want = np.array([float(f(a, b)) for a, b in pairs])
    bridge = NumpyFunction(f)
    assert len(pairs) > evaluation.FEW_POINTS
    many = bridge(pairs[:, :1], pairs[:, 1:])[0][:, 0]  # NumPy, every point at once
    k = evaluation.FEW_POINTS  # Python floats, point by point, a few points a call
    few = np.concatenate([bridge(pairs[i:i + k, :1], pairs[i:i + k, 1:])[0][:, 0] for i in range(0, len(pairs), k)])
    for got in (many, few):
        bad = np.flatnonzero((_bits(got) != _bits(want)) & ~(np.isnan(got) & np.isnan(want)))
        assert bad.size == 0, [(pairs[i].tolist(), got[i], want[i]) for i in bad[:5]]


def test_an_operation_without_a_numpy_form_is_refused_by_name():
    with pytest.raises(ParameterError, match="OP_EXP"):
        NumpyFunction(ca.Function("f", [A], [ca.exp(A)], ["a"], ["y"]))


def test_every_type_of_design_files_is_checked_both_ways():
    assert {type(ref) for ref in EVERY_TYPE.values()} == set(REFERENCE_TYPES.values())


@pytest.mark.parametrize("name", EVERY_TYPE)
def test_jet_and_casadi_jet_are_one_expression_everywhere_and_at_the_joints(name):
    ref = EVERY_TYPE[name]
    t = np.r_[_breaks(ref), np.linspace(-1.0, 45.0, 601)]
    k = evaluation.FEW_POINTS
    for order in (0, 2, ORDER):
        f = _casadi_function(ref, order)
        symbolic = np.array(f.map(t.size)(t)).T
        assert f.size1_out(0) == (order + 1) * ref.dimension
        many = ref.jet(t, order).reshape(t.size, -1)  # NumPy, every time at once
        few = np.concatenate([ref.vector(t[i:i + k], order) for i in range(0, 60, k)])  # floats, a few at a time
        scale = np.max(np.abs(symbolic), axis=0) + 1.0
        assert np.all(np.abs(many - symbolic) <= AGREEMENT_RTOL * scale), (name, order)
        assert np.all(np.abs(few - symbolic[:60]) <= AGREEMENT_RTOL * scale), (name, order)


@pytest.mark.parametrize("name", EVERY_TYPE)
def test_a_reference_pickles_with_its_built_jet(name):
    ref = EVERY_TYPE[name]
    t = np.linspace(0.0, 30.0, 11)
    before = ref.jet(t, 3)  # builds and keeps the jet's functions
    copy = pickle.loads(pickle.dumps(ref))
    assert copy == ref and np.array_equal(copy.jet(t, 3), before)


def _away_from_joints(ref):
    joints = np.array(_breaks(ref))
    t = np.linspace(0.2, 40.0, 500)
    return t[np.min(np.abs(t[:, None] - joints[None, :]), axis=1) > 10 * H]  # a derivative may step at a joint


@pytest.mark.parametrize("name", EVERY_TYPE)
def test_jet_derivatives_are_exact(name):
    ref = EVERY_TYPE[name]
    t = _away_from_joints(ref)
    up, down, mid = ref.jet(t + H, ORDER), ref.jet(t - H, ORDER), ref.jet(t, ORDER)
    fd = (up[:, :-1] - down[:, :-1]) / (2 * H)
    assert np.max(np.abs(fd - mid[:, 1:])) <= FD_TOL * max(1.0, np.max(np.abs(mid)))


@pytest.mark.parametrize("name", EVERY_TYPE)
def test_casadi_jet_derivatives_are_its_automatic_derivatives(name):
    # the CasADi side on its own: d/dt of each derivative, by CasADi's AD, is the next one
    ref = EVERY_TYPE[name]
    t, m = ca.SX.sym("t"), ref.dimension
    jet = ref.casadi_jet(t, ORDER)
    f = ca.Function("ad", [t], [ca.jacobian(jet[:-m], t), jet[m:]])
    times = _away_from_joints(ref)
    ad, closed = (np.array(x) for x in f.map(times.size)(times))
    assert np.max(np.abs(ad - closed)) <= AD_RTOL * max(1.0, np.max(np.abs(closed)))


@pytest.mark.parametrize("name", SMOOTH)
def test_continuous_up_to_the_smoothness_at_every_joint(name):
    ref = CASES[name]
    order = ref.smoothness
    assert order >= 4  # r + 1 for every built-in plant
    for b in _breaks(ref):
        left, right = ref.jet([b - EPS], order)[0], ref.jet([b], order)[0]
        assert np.max(np.abs(left - right)) <= CONTINUITY_TOL, (name, b)


def test_composite_is_c1_and_its_acceleration_steps_at_the_joints():
    ref = CASES["composite"]
    joint = ref.__dict__["_rows"][1, 0]  # line -> arc
    left, right = ref.jet([joint - EPS], 2)[0], ref.jet([joint], 2)[0]
    assert np.max(np.abs(left[:2] - right[:2])) <= CONTINUITY_TOL  # position and velocity
    assert np.linalg.norm(left[2]) == 0.0
    assert np.linalg.norm(right[2]) == pytest.approx(0.3**2 / 0.5, rel=1e-12)  # v^2 / R on the arc
    assert ref.smoothness == 1



#: Composite paths turning left, right and both ways, from several headings.
TURNS = {
    "right": Composite(speed=0.3, heading=0.3, segments=[{"type": "line", "length": 1.0},
                                                          {"type": "arc", "radius": 0.5, "angle": -HALF_PI},
                                                          {"type": "line", "length": 0.5}]),
    "left": Composite(speed=0.3, heading=-1.0, segments=[{"type": "arc", "radius": 0.5, "angle": 2.0},
                                                          {"type": "line", "length": 0.7}]),
    "s-bend": Composite(start=(1.0, -2.0), heading=2.5, speed=0.4,
                        segments=[{"type": "arc", "radius": 0.8, "angle": -2.2}, {"type": "arc", "radius": 0.3,
                                                                                  "angle": 1.4},
                                  {"type": "line", "length": 0.4}, {"type": "arc", "radius": 1.2, "angle": -0.9}]),
    "square right": Composite(speed=0.3, segments=[{"type": "line", "length": 1.0},
                                                   {"type": "arc", "radius": 0.5, "angle": -HALF_PI}] * 4,
                              periodic=True),
}


@pytest.mark.parametrize("name", TURNS)
def test_composite_position_and_velocity_are_continuous_at_every_joint(name):
    """Position and velocity (all a relative-degree-2 plant's feedforward needs continuous) meet at every
    joint and at the end, after left and right arcs alike; the velocity keeps the speed."""
    ref = TURNS[name]
    for b in _breaks(ref):
        left, right = ref.jet([b - EPS], 1)[0], ref.jet([b], 1)[0]
        assert np.max(np.abs(left - right)) <= CONTINUITY_TOL, (name, b)
        assert np.linalg.norm(right[1]) == pytest.approx(ref.speed, rel=1e-12)

def test_composite_geometry_and_after_the_end():
    ref = Composite(start=(1.0, 2.0), heading=0.0, speed=0.5,
                    segments=[{"type": "line", "length": 1.0}, {"type": "arc", "radius": 1.0, "angle": HALF_PI}])
    assert ref.total_duration == pytest.approx(2.0 + math.pi, rel=1e-15)
    end = ref.jet([ref.total_duration], 1)[0]
    assert np.allclose(end[0], [3.0, 3.0], atol=1e-14) and np.allclose(end[1], [0.0, 0.5], atol=1e-15)
    later = ref.jet([ref.total_duration + 4.0], 2)[0]  # straight on, along the final heading
    assert np.allclose(later, [[3.0, 5.0], [0.0, 0.5], [0.0, 0.0]], atol=1e-14)
    rounded = CASES["composite periodic"]
    P = rounded.total_duration
    t = np.linspace(0, P, 50)
    assert np.allclose(rounded.jet(t, 3), rounded.jet(t + 3 * P, 3), atol=1e-12)


def test_spline_interpolates_and_rests_at_its_ends():
    ref = CASES["spline"]
    assert np.allclose(ref.jet(list(ref.times), 0)[:, 0], ref.points, atol=1e-14)
    ends = ref.jet([0.0, 15.0, -3.0, 40.0], ref.smoothness)
    assert np.max(np.abs(ends[:, 1:])) <= 1e-12  # at rest at both ends and while holding
    assert np.allclose(ends[2, 0], ref.points[0]) and np.allclose(ends[3, 0], ref.points[-1])


@pytest.mark.parametrize("name", ["spline periodic", "waypoints periodic"])
def test_periodic_types_repeat(name):
    ref = CASES[name]
    pieces = ref.__dict__["_piecewise"]
    P = pieces.breaks[-1] - pieces.breaks[0]
    t = np.linspace(0.0, P, 77)
    assert np.allclose(ref.jet(t, ORDER), ref.jet(t + 2 * P, ORDER), atol=1e-10)


def test_waypoints_pass_through_the_points_at_the_nominal_speed():
    ref = Waypoints(points=[[0, 0], [1, 0], [2, 0], [3, 0]], speed=0.2)
    assert ref.total_duration == pytest.approx(3 / 0.2 + 0.5 * (5 + 5), rel=1e-14)
    t = np.linspace(0, ref.total_duration, 4001)
    jet = ref.jet(t, 1)
    assert np.max(np.abs(jet[:, 1, 0])) == pytest.approx(0.2, rel=1e-9)  # never faster than asked on a line
    cruise = (t > 5.0) & (t < ref.total_duration - 5.0)
    assert np.allclose(jet[cruise, 1, 0], 0.2, rtol=1e-9)
    assert np.allclose(jet[[0, -1], 0], [[0, 0], [3, 0]], atol=1e-12) and np.all(jet[[0, -1], 1] == 0.0)
    loop = CASES["waypoints periodic"]
    near = np.min(np.linalg.norm(loop.jet(np.linspace(0, 40, 40001), 0)[:, 0][:, None, :]
                                 - np.array(loop.points)[None], axis=2), axis=0)
    assert np.all(near <= 1e-3 * 0.3)  # within one sample's travel of each point



@pytest.mark.parametrize("points, periodic", [([[0, 0], [2, 1]], False), ([[0, 0], [1, 1], [2, 0], [3, 1]], False),
                                              ([[0, 0], [1, 1], [2, 0]], True)])
def test_waypoints_take_their_total_time(points, periodic):
    """``total_time`` is the whole time from the start to the arrival at rest at the last point (the ramps
    included), or the period of a loop; the segments are timed by their chord lengths."""
    ref = Waypoints(points=points, total_time=20.0, periodic=periodic)
    assert ref.total_duration == pytest.approx(20.0, rel=1e-14)
    end = ref.jet([20.0], 1)[0]
    assert np.allclose(end[0], points[0] if periodic else points[-1], atol=1e-12)
    if periodic:
        assert np.allclose(ref.jet(np.linspace(0, 20, 41), 2), ref.jet(np.linspace(20, 40, 41), 2), atol=1e-10)
        return
    assert np.all(end[1] == 0.0)
    before = ref.jet([19.5], 1)[0]  # not yet arrived: still moving towards the last point
    assert np.linalg.norm(before[0] - points[-1]) > 0.0 and np.linalg.norm(before[1]) > 0.0
    if len(points) == 2:  # a straight move, symmetric in time: half way at half the time
        assert np.allclose(ref.jet([10.0], 0)[0, 0], np.mean(points, axis=0), atol=1e-12)

@pytest.mark.parametrize("q, factor", [(1, 1.5), (2, 1.875), (3, 2.1875), (4, 2.4609375)])
def test_rest_to_rest_peak_speed_and_rest(q, factor):
    ref = RestToRest(start=[1, 1], goal=[4, 5], move_time=20.0, start_time=2.0, continuity=q)
    t = np.linspace(0, 30, 30001)
    jet = ref.jet(t, q + 1)
    assert np.max(np.linalg.norm(jet[:, 1], axis=1)) == pytest.approx(factor * 5.0 / 20.0, rel=1e-12)
    ends = ref.jet([2.0, 22.0], q)
    assert np.allclose(ends[:, 0], [[1, 1], [4, 5]], atol=1e-12) and np.max(np.abs(ends[:, 1:])) <= 1e-12
    assert ref.smoothness == q
    assert np.linalg.norm(ref.jet([2.0], q + 1)[0, q + 1]) > 0  # exactly C^q at the start: derivative q+1 jumps


def test_smoothness_follows_the_plant():
    for order in (3, 4, 5, 6):
        assert RestToRest().with_continuity(order).smoothness == order
        spline = CASES["spline"].with_continuity(order)
        assert spline.smoothness >= order and spline.degree % 2 == 1
    assert CASES["spline degree 7"].with_continuity(4) is CASES["spline degree 7"]
    with pytest.raises(ParameterError, match="reference.degree: a spline of degree 3 has 2 continuous"):
        Spline(points=[[0, 0], [1, 1]], times=[0, 5], degree=3).with_continuity(4)
    with pytest.raises(ParameterError, match="reference.continuity"):
        RestToRest(continuity=2).with_continuity(3)
    assert CASES["composite"].with_continuity(4) is CASES["composite"]  # C^1 by nature: notes, not an error


# --------------------------------------------------------------------------- design files

def test_registered_types_and_their_keys():
    assert set(REFERENCE_TYPES) >= {"circle", "lemniscate", "line", "waypoints", "spline", "composite",
                                    "rest_to_rest"}
    for name in ("waypoints", "spline", "composite", "rest_to_rest"):
        data = tomllib.loads(builtin_design_text(name))
        assert data["reference"]["type"] == name
        assert type(reference_from_table(data["reference"])) is REFERENCE_TYPES[name]


@pytest.mark.parametrize("name", ["waypoints", "spline", "composite", "rest_to_rest"])
def test_example_designs_load_by_name_and_are_feasible(name):
    from flatdesign.simulation.feasibility import feasibility_data
    assert name in BUILTIN_DESIGNS
    d = load_design(name)
    assert d.name == name and type(d.reference) is REFERENCE_TYPES[name]
    assert feasibility_data(d).feasible


BAD = [
    ('points = [[0.0, 0.0]]', "reference.points: expected at least 2 points, got 1"),
    ('points = [[0.0, 0.0], [1.0, 1.0], [1.0, 1.0]]', "reference.points[2]: repeats reference.points[1]"),
    ('points = [[0.0, 0.0], [nan, 1.0]]', "reference.points[1][0]: expected a finite number"),
    ('points = [[0.0, 0.0], [1.0, inf]]', "reference.points[1][1]: expected a finite number"),
    ('points = [[0.0, 0.0], [1.0, "a"]]', "reference.points[1][1]: expected a number"),
    ('points = [[0.0, 0.0], [1.0, 1.0, 2.0]]', "reference.points[1]: expected a point of 2 coordinates"),
]


@pytest.mark.parametrize("kind", ["waypoints", "spline"])
@pytest.mark.parametrize("points, message", BAD)
def test_bad_points_exit_2_one_line(tmp_path, capsys, kind, points, message):
    text = builtin_design_text(kind)
    old = next(line for line in text.splitlines() if line.startswith("points = "))
    n = points.count("[") - 1
    text = text.replace(old, points)
    if kind == "spline":
        text = text.replace(next(line for line in text.splitlines() if line.startswith("times = ")),
                            f"times = {list(map(float, range(0, 10 * n, 10)))}").replace("periodic = true",
                                                                                          "periodic = false")
    path = tmp_path / "bad.toml"
    path.write_text(text)
    assert main(["simulate", "--design", str(path)]) == 2
    cap = capsys.readouterr()
    assert cap.out == "" and cap.err.count("\n") == 1 and "Traceback" not in cap.err
    assert message in cap.err


@pytest.mark.parametrize("table, message", [
    ({"type": "spline", "points": [[0, 0], [1, 1]], "times": [0, 5], "degree": 3},
     "reference.degree: a spline of degree 3 has 2 continuous derivatives; this plant needs 3"),
    ({"type": "spline", "points": [[0, 0], [1, 1], [2, 0]], "times": [0, 5, 5]}, "reference.times[2]: expected "
                                                                                  "times increasing strictly"),
    ({"type": "spline", "points": [[0, 0], [1, 1], [2, 0]], "times": [0, 5, 9], "periodic": True},
     "reference.points: a periodic spline must end where it starts"),
    ({"type": "spline", "points": [[0, 0], [1, 1]], "times": [0, 5], "degree": 4}, "reference.degree: expected an "
                                                                                   "odd spline degree"),
    ({"type": "waypoints", "points": [[0, 0], [1, 1]]}, "reference.speed: waypoints need either a speed"),
    ({"type": "waypoints", "points": [[0, 0], [1, 1]], "speed": 0.1, "total_time": 9.0}, "got both"),
    ({"type": "waypoints", "points": [[0, 0], [1, 1], [2, 0]], "speed": [0.1]}, "reference.speed: expected a list "
                                                                                 "of 2 numbers"),
    ({"type": "composite", "segments": []}, "reference.segments: expected at least one segment"),
    ({"type": "composite", "segments": [{"type": "arc", "radius": 1.0, "angle": 0.0}]}, "reference.segments[0]"
                                                                                       ".angle: expected a nonzero"),
    ({"type": "composite", "segments": [{"type": "line", "lenght": 1.0}]}, "reference.segments[0].lenght: unknown"),
    ({"type": "composite", "segments": [{"type": "spiral"}]}, "reference.segments[0].type: expected 'line' or"),
    ({"type": "composite", "periodic": True, "segments": [{"type": "line", "length": 1.0},
                                                          {"type": "arc", "radius": 0.5, "angle": 3.1416}]},
     "reference.segments: a periodic composite path must end where it starts"),
    ({"type": "rest_to_rest", "start": [1, 1], "goal": [1, 1]}, "reference.goal: equals reference.start"),
    ({"type": "rest_to_rest", "continuity": 2}, "reference.continuity: 2 zero end derivatives"),
    ({"type": "rest_to_rest", "move_time": -1.0}, "reference.move_time: expected a positive number"),
])
def test_bad_reference_tables_name_the_key(table, message):
    data = tomllib.loads(builtin_design_text("default"))
    data["reference"] = table
    with pytest.raises(DesignFileError) as err:
        design_from_dict(data, "bad.toml")
    assert message in str(err.value)


def test_a_spline_too_rough_for_the_plant_is_one_line_exit_2(tmp_path, capsys):
    text = builtin_design_text("spline").replace("degree = 5 ", "degree = 3 ")
    path = tmp_path / "rough.toml"
    path.write_text(text)
    assert main(["simulate", "--design", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "reference.degree: a spline of degree 3" in err and "use degree >= 5" in err


# --------------------------------------------------------------------------- unit sanity

@pytest.mark.parametrize("ref, key", [
    (Line(heading=90.0), "reference.heading"),
    (Circle(phase=-180.0), "reference.phase"),
    (Lemniscate(phase=45.0 * 8), "reference.phase"),
    (Composite(heading=7.0, segments=[{"type": "line", "length": 1.0}]), "reference.heading"),
    (Composite(segments=[{"type": "arc", "radius": 1.0, "angle": 90.0}]), "reference.segments[0].angle"),
])
def test_reference_angles_above_two_pi_give_a_degrees_note(ref, key):
    d = dataclasses.replace(load_design("default"), reference=ref)
    notes = [n for n in d.notes() if "did you mean degrees" in n]
    assert len(notes) == 1 and notes[0].startswith(key)
    assert not [n for n in dataclasses.replace(d, reference=Line(heading=6.0)).notes() if "degrees" in n]


def test_degrees_note_in_simulate_json_and_text(tmp_path, capsys):
    text = builtin_design_text("default").replace('type = "circle"', 'type = "line"\nheading = 90.0').replace(
        "radius = 1.5                # m\ncenter = [0.0, 0.0]         # m\n", "").replace(
        'direction = "ccw"\nphase = 0.0                 # rad: the reference starts at (1.5, 0)\n', "").replace(
        "duration = 300.0", "duration = 5.0").replace("pose = [1.7, -0.2, 1.5707963267948966]",
                                                      "pose = [0.0, 0.0, 1.5707963267948966]")
    path = tmp_path / "deg.toml"
    path.write_text(text)
    assert main(["simulate", "--json", "--design", str(path)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert any(n.startswith("reference.heading: 90 rad") and "did you mean degrees" in n for n in out["notes"])
    assert main(["simulate", "--design", str(path)]) == 0
    assert "note: reference.heading: 90 rad is more than 2 pi; did you mean degrees" in capsys.readouterr().out


def test_misspelled_design_name_suggests_from_the_cli(capsys):
    assert main(["simulate", "--design", "defualt"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "did you mean 'default'?" in err
    assert main(["simulate", "--design", "waypionts"]) == 2
    assert "did you mean 'waypoints'?" in capsys.readouterr().err


# --------------------------------------------------------------------------- end to end, every plant

#: A plant, its parameters and an outer loop per built-in plant (the examples are written for the DDWMR).
PLANTS = {
    "ddwmr": ({"model": "ddwmr", "wheel_radius": 0.033, "track_width": 0.16, "wheel_speed_max": 6.67},
              {"type": "pid", "kp": 27.0, "ki": 27.0, "kd": 9.0}),
    "ddwmr_dynamic": ({"model": "ddwmr_dynamic", "wheel_radius": 0.033, "track_width": 0.16, "mass": 1.0,
                       "yaw_inertia": 0.01, "torque_max": 0.01}, {"type": "poles", "pole": 2.0}),
    "car": ({"model": "car", "wheelbase": 0.2, "steering_max": 0.5, "speed_max": 0.5},
            {"type": "pid", "kp": 27.0, "ki": 27.0, "kd": 9.0}),
}
#: Tracking error allowed when the plant starts on the reference (m): what the sampled loop leaves.
ON_PATH_ERROR_M = 0.01


def plant_design(plant, kind, duration=20.0, reference=None):
    """The example design ``kind`` on ``plant``, starting on its reference (at rest or at its speed)."""
    from flatdesign.control.inner_loop import inner_loop
    data = tomllib.loads(builtin_design_text(kind))
    table, controller = PLANTS[plant]
    data.update(plant=table, controller=dict(controller, sample_time=0.01), duration=duration)
    data.pop("measurement_noise")
    if reference is not None:
        data["reference"] = reference
    data["initial"] = {"pose": [0.0, 0.0, 0.0]}
    d = design_from_dict(data, f"{kind}.toml")
    loop = inner_loop(d.model)
    t = d.sample_times()
    jet = d.reference_vector(t)
    ff = loop.feedforward(jet, d.plant.vector, loop.chart_for_direction(1))
    moving = np.linalg.norm(jet[:, loop.flat_dimension:2 * loop.flat_dimension], axis=1) > 0
    k = int(np.flatnonzero(moving & np.all(np.isfinite(ff["x"]), axis=1))[0])  # at rest: the heading it leaves in
    values = dict(zip(loop.plant_states, ff["x"][k]))
    values.update(zip(loop.prolongation_states, ff["zeta"][k]))
    if k > 0:  # at rest: only the pose carries over
        values = {s: (v if s in loop.plant_states[:3] else 0.0) for s, v in values.items()}
    values.update(zip(loop.flat_output, d.reference.jet([0.0], 0)[0, 0]))
    initial = {item.key: [float(values.get(s, 0.0)) for s in item.symbols] for item in d.model.initial}
    return dataclasses.replace(d, initial=d.initial.replace(**initial))


def _simulate(d):
    from flatdesign.simulation.metrics import simulation_metrics
    from flatdesign.simulation.simulator import simulate
    return simulation_metrics(simulate(d))


@pytest.mark.parametrize("plant", list(PLANTS))
@pytest.mark.parametrize("kind", ["waypoints", "spline", "composite", "rest_to_rest"])
def test_each_type_runs_on_each_plant(plant, kind):
    from flatdesign.simulation.feasibility import feasibility_data
    d = plant_design(plant, kind)
    assert d.reference.smoothness >= d.order + 1 or kind == "composite"
    report = feasibility_data(d)
    assert report.feasible
    m = _simulate(d)
    assert m["actuator_limit_respected"]
    assert np.isfinite(m["max_error_m"])
    if kind != "composite" or d.order == 2:  # a composite path's joints kick a relative-degree-3 plant
        assert m["max_error_m"] <= ON_PATH_ERROR_M, (plant, kind, m["max_error_m"])


@pytest.mark.parametrize("kind", ["waypoints", "composite"])
def test_sweep_and_bound_run_on_the_new_types(kind, capsys):
    assert main(["sweep", "--design", kind, "--runs", "3", "--duration", "10", "--json", "--workers", "1"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["runs"] == 3 and out["feasibility"]["feasible"] and "notes" in out
    if kind == "composite":
        from flatdesign.simulation.min_time import minimum_time
        d = dataclasses.replace(load_design(kind), duration=30.0)
        assert minimum_time(d, intervals=20).converged
