"""Design files: built-ins, paths, and clear errors naming the key."""

import dataclasses
import math

import pytest

from flatdesign.control.controller import ControllerConfig
from flatdesign.simulation.design import Design, load_design
from flatdesign.errors import DesignFileError, ParameterError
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
    assert (d.robot.wheel_radius, d.robot.track_width, d.robot.wheel_speed_max) == (0.033, 0.16, 6.67)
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
    ("[robot]", "[robot]\ncolour = 1", "robot.colour: unknown key"),
    ('name = "default"', 'name = "default"\nbogus = 1', "bogus: unknown key"),
    ('type = "circle"', 'type = "spiral"', "reference.type"),
    ("speed = 0.1 ", "speed = [0.1] ", "initial.speed"),
    ("pose = [1.7, -0.2, 1.5707963267948966]", "pose = [1.7, -0.2]", "initial.pose"),
    ("wheel_speed_max = 6.67", "wheel_speed_max = 0", "robot.wheel_speed_max"),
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
    d2 = dataclasses.replace(d, initial=dataclasses.replace(d.initial, pose=(0.0, 0.0, 0.0)))
    assert d2.initial.pose == (0.0, 0.0, 0.0)
    with pytest.raises(ParameterError, match="initial.speed"):
        dataclasses.replace(d.initial, speed=float("nan"))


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


def test_duration_is_capped():
    from flatdesign.simulation.design import MAX_SAMPLES
    d = load_design("default")
    with pytest.raises(ParameterError, match=rf"duration: expected at most {MAX_SAMPLES} samples"):
        dataclasses.replace(d, duration=1e9)
    longest = (MAX_SAMPLES - 1) * d.controller.sample_time
    assert dataclasses.replace(d, duration=longest).n_samples == MAX_SAMPLES  # no array is allocated here


def test_huge_duration_in_file_names_duration(tmp_path):
    with pytest.raises(DesignFileError, match=r"duration: expected at most 10000000 samples"):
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
