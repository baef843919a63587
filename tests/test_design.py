"""Design files: built-ins, paths, and clear errors naming the key."""

import dataclasses
import math

import pytest

from flatdesign.control.controller import ControllerConfig
from flatdesign.errors import DesignFileError, ParameterError
from flatdesign.simulation.design import Design, load_design
from flatdesign.simulation.references import Circle

DEFAULT_TOML = (__import__("importlib.resources").resources.files("flatdesign") / "designs" / "default.toml").read_text()


@pytest.mark.parametrize("name", ["default", "paper"])
def test_builtin_designs_load(name):
    d = load_design(name)
    assert isinstance(d, Design) and d.name == name
    assert isinstance(d.reference, Circle) and d.reference.radius == 1.5
    assert isinstance(d.controller_config(), ControllerConfig)


def test_default_matches_brief():
    d = load_design("default")
    assert d.model.name == "ddwmr"
    assert (d.plant.wheel_radius, d.plant.track_width, d.plant.wheel_speed_max) == (0.033, 0.16, 6.67)
    assert d.initial.pose == (1.7, -0.2, math.pi / 2) and d.initial.speed == 0.1
    assert d.controller.sample_time == 0.01 and d.duration == 300.0
    assert d.controller.certificate.ok


def test_load_from_path(tmp_path):
    p = tmp_path / "mine.toml"
    p.write_text(DEFAULT_TOML.replace('name = "default"', 'name = "mine"').replace("speed = 0.15", "speed = 0.1"))
    d = load_design(str(p))
    assert d.name == "mine" and d.reference.speed == 0.1


def _with(tmp_path, old, new):
    assert old in DEFAULT_TOML
    p = tmp_path / "bad.toml"
    p.write_text(DEFAULT_TOML.replace(old, new, 1))
    return p


@pytest.mark.parametrize("old, new, key", [
    ("radius = 1.5 ", "radius = -1.0 ", "reference.radius: expected a positive number in m, got -1.0"),
    ("sample_time = 0.01", "sample_time = 0.0", "controller.sample_time"),
    ("kp = 27.0", "kp = nan", "controller.kp"),
    ("kp = 27.0", 'kp = "nine"', "controller.kp"),
    ("radius = 1.5 ", "radiuss = 1.5 ", "reference.radiuss: unknown key"),
    ("[plant]", "[plant]\ncolour = 1", "plant.colour: unknown parameter of plant 'ddwmr'"),
    ('model = "ddwmr"', 'model = "ddwmr_dynamc"', "did you mean 'ddwmr_dynamic'"),
    ("wheel_radius = 0.033", "wheel_radius = 5e-324", "plant.wheel_radius: expected a number in [0.005, 1] m"),
    ("track_width = 0.160", "track_width = 1e300", "plant.track_width"),
    ('name = "default"', 'name = "default"\nbogus = 1', "bogus: unknown key"),
    ('type = "circle"', 'type = "spiral"', "reference.type"),
    ("speed = 0.1 ", "speed = [0.1, 2] ", "initial.speed"),
    ("speed = 0.15", "speed = 1e300", "reference.speed: expected a number in"),
    ('name = "default"', 'name = "a\\\\\\nb"', "name: expected 1 to 64 letters"),
    ("sample_time = 0.01", "sample_time = 1e300", "controller.sample_time: expected a number in"),
    ("pose = [1.7, -0.2, 1.5707963267948966]", "pose = [1.7, -0.2]", "initial.pose"),
    ("wheel_speed_max = 6.67", "wheel_speed_max = 0", "plant.wheel_speed_max"),
    ('type = "none"', 'type = "gaussian"\nstd = [-1.0, 0.0]', "disturbance.std[0]"),
    ("duration = 300.0", "duration = -3.0", "duration"),
])
def test_bad_design_names_key(tmp_path, old, new, key):
    with pytest.raises(DesignFileError, match=key.replace("[", r"\[").replace("]", r"\]")):
        load_design(_with(tmp_path, old, new))


def test_invalid_toml_and_missing_file(tmp_path):
    p = tmp_path / "x.toml"
    p.write_text("robot = [")
    with pytest.raises(DesignFileError, match="invalid TOML"):
        load_design(p)
    with pytest.raises(DesignFileError, match="no such file"):
        load_design(tmp_path / "missing.toml")


def test_replace_is_validated():
    d = load_design("default")
    d2 = dataclasses.replace(d, initial=d.initial.replace(pose=(0.0, 0.0, 0.0)))
    assert d2.initial.pose == (0.0, 0.0, 0.0)
    with pytest.raises(ParameterError, match="initial.speed"):
        d.initial.replace(speed=float("nan"))


def test_the_older_robot_table_is_the_ddwmr():
    """paper.toml keeps the [robot] table of designs written before plants had names."""
    from flatdesign.simulation.design import builtin_design_text
    assert "\n[robot]" in builtin_design_text("paper") and "\n[plant]" not in builtin_design_text("paper")
    d = load_design("paper")
    assert d.model.name == "ddwmr" and d.plant.wheel_speed_max == 6.67


def test_unit_slips_give_notes():
    d = load_design("default")
    notes = dataclasses.replace(d, initial=d.initial.replace(pose=(1.7, -0.2, 90.0))).notes()
    assert len(notes) == 1 and "did you mean degrees" in notes[0] and "1.5708 rad" in notes[0]
    assert d.notes() == []


@pytest.mark.parametrize("ctl, expected_num", [
    ('type = "pid"\nkp = 3.0\nki = 1.0\nkd = 3.0', [-3.0, -3.0, -1.0]),
    ('type = "tf"\nexpr = "-(9 + 6*s)"', [-6.0, -9.0]),
    ('type = "polynomial"\nnum = [-6.0, -9.0]\nden = [1.0]', [-6.0, -9.0]),
])
def test_controller_types(tmp_path, ctl, expected_num):
    p = _with(tmp_path, 'type = "pid"\nkp = 27.0                   # 1/s^2\nki = 27.0                   # 1/s^3\n'
                        'kd = 9.0                    # 1/s', ctl)
    G = load_design(p).controller.transfer_function
    assert G.num[0][0].tolist() == pytest.approx(expected_num)


DEFAULT_GAINS = ('type = "pid"\nkp = 27.0                   # 1/s^2\nki = 27.0                   # 1/s^3\n'
                 'kd = 9.0                    # 1/s')


def test_duration_is_capped_by_the_memory_bound():
    from flatdesign.simulation.design import MAX_RUN_BYTES, run_bytes
    d = load_design("default")
    with pytest.raises(ParameterError, match=r"duration: expected a run that fits in 1 GiB"):
        dataclasses.replace(d, duration=1e9)
    per_sample = run_bytes(d.model, 1, 6)
    longest = (MAX_RUN_BYTES // per_sample - 1) * d.controller.sample_time
    ok = dataclasses.replace(d, duration=longest)  # no array is allocated here
    assert run_bytes(d.model, ok.n_samples, 6) <= MAX_RUN_BYTES
    with pytest.raises(ParameterError, match="duration"):
        dataclasses.replace(d, duration=longest * 1.01)


def test_huge_duration_in_file_names_duration(tmp_path):
    with pytest.raises(DesignFileError, match=r"duration: expected a run that fits in 1 GiB"):
        load_design(_with(tmp_path, "duration = 300.0", "duration = 1e9"))


@pytest.mark.parametrize("ctl, key", [
    ("", "controller.kp"),                                   # empty table: type pd, no gains
    ('type = "pd"\nkp = 2.0', "controller.kd"),
    ('type = "pid"\nkp = 3.0\nkd = 3.0', "controller.ki"),
    ('type = "tf"', "controller.expr"),
    ('type = "polynomial"\nnum = [-6.0, -9.0]', "controller.den"),
])
def test_missing_gain_names_key(tmp_path, ctl, key):
    with pytest.raises(DesignFileError, match=rf"{key}: missing key"):
        load_design(_with(tmp_path, DEFAULT_GAINS, ctl))


def test_empty_controller_table_is_rejected():
    from flatdesign.simulation.design import design_from_dict
    data = {"duration": 1.0, "robot": {"wheel_radius": 0.033, "track_width": 0.16, "wheel_speed_max": 6.67},
            "reference": {}, "controller": {}, "initial": {"pose": [1.7, -0.2, 0.0]}}
    with pytest.raises(DesignFileError, match=r"controller\.kp: missing key"):
        design_from_dict(data)


def test_unstable_sampled_dynamics_rejected(tmp_path):
    # The default PID (triple pole at -3 rad/s) is stable sampled at 10 Hz, unstable at 2 Hz.
    d = load_design("default")
    assert d.controller.sampled_stability.stable
    assert load_design(_with(tmp_path, "sample_time = 0.01", "sample_time = 0.1")).controller.sampled_stability.stable
    with pytest.raises(DesignFileError, match=r"controller\.sample_time: .*unstable.*spectral radius 5\.68"):
        load_design(_with(tmp_path, "sample_time = 0.01", "sample_time = 0.5"))


def test_a_designs_guard_floor_is_the_one_used(tmp_path):
    """``controller.guard_floor`` 0.1 m/s (the plant's is 0.02): the controller guards, the feasibility check
    and the continuous loop refuse, with the design's floor; at 0.05 m/s only the design's floor is hit."""
    import numpy as np

    from flatdesign.control.controller import SampledController
    from flatdesign.simulation.feasibility import feasibility_data
    from flatdesign.simulation.simulator import simulate_continuous
    plain = load_design("default")
    assert plain.model.plant.guard.floor == 0.02
    d = load_design(_with(tmp_path, "guard_floor = 0.02 ", "guard_floor = 0.1 "))
    assert d.controller.guard_floor == 0.1 and d.controller_config().guard_floor == 0.1
    on_path = [1.5, 0.0, math.pi / 2]
    ref = d.reference_vector([0.0])[0]
    for design, singular in ((plain, False), (d, True)):
        ctrl = SampledController(design.controller_config())
        ctrl.reset(0.05)
        assert ctrl.step(on_path, ref)[1][1] == singular
    assert feasibility_data(d, duration=1.0).guard_floor == 0.1
    slow = dataclasses.replace(d, initial=d.initial.replace(speed=0.05), duration=0.1)
    with pytest.raises(ParameterError, match=r"expected \|u\| >= 0.1 m/s, got 0.05"):
        simulate_continuous(slow)
    assert np.all(np.isfinite(simulate_continuous(dataclasses.replace(slow, controller=plain.controller)).error))
