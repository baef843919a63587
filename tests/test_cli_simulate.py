"""``flatdesign simulate``: JSON keys, default targets, notes on failed criteria, bad designs and paths."""

import json

from flatdesign.cli import main
from flatdesign.simulation.metrics import METRIC_NAMES


def test_json_default_meets_targets(capsys):
    assert main(["simulate", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(METRIC_NAMES) | {"criterion1", "criterion2", "design"} <= set(out)
    assert out["max_error_m"] <= 0.31 and out["settling_time_s"] <= 10
    assert out["steady_state_mean_error_m"] <= 1e-4 and out["actuator_limit_respected"]
    assert out["criterion1"] and out["criterion2"]


def test_each_actuator_figure_carries_its_unit(capsys):
    """The car's actuators are a speed and a steering angle: each peak and limit says which it is."""
    assert main(["simulate", "--design", "car"]) == 0
    lines = {ln.split()[0]: ln for ln in capsys.readouterr().out.splitlines() if ln.strip()}
    assert lines["peak_actuators"].endswith(" m/s, 0.6 rad") and " m/s, " in lines["peak_actuators"]
    assert lines["actuator_limits"].split(None, 1)[1] == "0.6 m/s, 0.6 rad"
    # the integral of each actuator's square: a speed's and a steering angle's, summed
    assert lines["actuator_energy"].endswith(" (m/s)^2 s + rad^2 s")
    assert main(["simulate", "--design", "car", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["actuator_units"] == ["m/s", "rad"]


def test_text_paper_states_criterion2(capsys):
    assert main(["simulate", "--design", "paper"]) == 0
    assert "does NOT meet Criterion 2" in capsys.readouterr().out


def test_plot(tmp_path, capsys):
    assert main(["simulate", "--design", "paper", "--json", "--plot", str(tmp_path)]) == 0
    names = sorted(p.name for p in tmp_path.glob("*.png"))
    assert names == ["actuators.png", "error_log.png", "fig15_trajectory.png", "fig16_rates.png",
                     "fig17_errors.png"]
    assert sorted(p.name for p in tmp_path.iterdir()) == names  # nothing else, no temporary file


def test_bad_design_exit_2_one_line(tmp_path, capsys):
    p = tmp_path / "bad.toml"
    p.write_text('duration = 1.0\n[robot]\nwheel_radius = -1\ntrack_width = 0.1\nwheel_speed_max = 1\n')
    assert main(["simulate", "--design", str(p)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "robot.wheel_radius" in err


DEFAULT_TOML = (__import__("importlib.resources").resources.files("flatdesign") / "designs" / "default.toml").read_text()
DEFAULT_GAINS = ('type = "pid"\nkp = 27.0                   # 1/s^2\nki = 27.0                   # 1/s^3\n'
                 'kd = 9.0                    # 1/s')


def _design(tmp_path, *replacements):
    text = DEFAULT_TOML
    for old, new in replacements:
        assert old in text
        text = text.replace(old, new, 1)
    p = tmp_path / "design.toml"
    p.write_text(text)
    return str(p)


def _one_line_error(capsys, *keys):
    cap = capsys.readouterr()
    assert cap.out == "" and cap.err.count("\n") == 1 and "Traceback" not in cap.err
    for key in keys:
        assert key in cap.err
    return cap.err


def test_bad_plot_directory_fails_before_simulating(tmp_path, capsys, monkeypatch):
    import flatdesign.simulation.simulator

    def boom(*args, **kwargs):
        raise AssertionError("simulated although the plot directory is unusable")

    monkeypatch.setattr(flatdesign.simulation.simulator, "simulate", boom)
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    for bad in (str(blocker / "x"), "/etc/passwd/x"):
        assert main(["simulate", "--plot", bad]) == 2
        _one_line_error(capsys, "plot directory", bad)


def test_json_has_sampled_radius_and_no_notes(tmp_path, capsys):
    assert main(["simulate", "--json", "--design", _design(tmp_path, ("duration = 300.0", "duration = 30.0"))]) == 0
    out = json.loads(capsys.readouterr().out)
    assert 0 < out["sampled_spectral_radius"] < 1
    assert out["notes"] == []


def test_saturation_is_never_silent(tmp_path, capsys):
    """A certified loop can still diverge under saturation: G = -(108 s + 81)/(s^2 + 12 s + 54), error
    poles (s + 3)^4, passes both criteria but saturates almost always on the default circle."""
    path = _design(tmp_path, (DEFAULT_GAINS, 'type = "polynomial"\nnum = [-108.0, -81.0]\nden = [1.0, 12.0, 54.0]'),
                   ("duration = 300.0", "duration = 60.0"))
    assert main(["simulate", "--json", "--design", path]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["criterion1"] and out["criterion2"]
    assert out["saturated_fraction"] > 0.9 and not out["settled"]
    assert any("does NOT settle" in n for n in out["notes"])
    assert any("saturated" in n for n in out["notes"])


# G = -(3 s + 2)(s - 1)/(s - 1): the minimal realization the controller runs is the PD loop -(2 + 3 s)
# (stable when sampled), but the cancellation at s = 1 hides an unstable mode, so Criterion 1 fails.
CANCELLING = 'type = "polynomial"\nnum = [-3.0, 1.0, 2.0]\nden = [1.0, -1.0]'


def test_text_notes_criterion1(tmp_path, capsys):
    path = _design(tmp_path, (DEFAULT_GAINS, CANCELLING), ("duration = 300.0", "duration = 5.0"))
    assert main(["simulate", "--design", path]) == 0
    out = capsys.readouterr().out
    assert "note: this outer loop does NOT meet Criterion 1 (G has a pole/zero cancellation" in out
    assert "sampled_spectral_radius" in out


def test_json_notes_criterion1(tmp_path, capsys):
    path = _design(tmp_path, (DEFAULT_GAINS, CANCELLING), ("duration = 300.0", "duration = 5.0"))
    assert main(["simulate", "--json", "--design", path]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["criterion1"] is False
    assert any("Criterion 1" in note for note in out["notes"])
    assert out["sampled_spectral_radius"] < 1


def test_json_paper_notes_criterion2(capsys):
    assert main(["simulate", "--json", "--design", "paper"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["criterion2"] is False and any("Criterion 2" in note for note in out["notes"])


def test_unstable_sample_time_exit_2(tmp_path, capsys):
    assert main(["simulate", "--design", _design(tmp_path, ("sample_time = 0.01", "sample_time = 0.5"))]) == 2
    _one_line_error(capsys, "controller.sample_time", "spectral radius")


def test_huge_duration_exit_2(tmp_path, capsys):
    assert main(["simulate", "--design", _design(tmp_path, ("duration = 300.0", "duration = 1e9"))]) == 2
    _one_line_error(capsys, "duration", "fits in 1 GiB")


def test_empty_controller_exit_2(tmp_path, capsys):
    assert main(["simulate", "--design", _design(tmp_path, (DEFAULT_GAINS, ""))]) == 2
    _one_line_error(capsys, "controller.kp: missing key")

