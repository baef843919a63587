"""``flatdesign simulate``: JSON keys, default targets, bad designs."""

import json

from flatdesign.cli import main
from flatdesign.metrics import METRIC_NAMES


def test_json_default_meets_targets(capsys):
    assert main(["simulate", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(METRIC_NAMES) | {"criterion1", "criterion2", "design"} <= set(out)
    assert out["max_error_m"] <= 0.31 and out["settling_time_s"] <= 10
    assert out["steady_state_mean_error_m"] <= 1e-4 and out["wheel_limit_respected"]
    assert out["criterion1"] and out["criterion2"]


def test_text_paper_states_criterion2(capsys):
    assert main(["simulate", "--design", "paper"]) == 0
    assert "does NOT meet Criterion 2" in capsys.readouterr().out


def test_plot(tmp_path, capsys):
    assert main(["simulate", "--design", "paper", "--json", "--plot", str(tmp_path)]) == 0
    names = sorted(p.name for p in tmp_path.glob("*.png"))
    assert names == ["fig15_trajectory.png", "fig16_rates.png", "fig17_errors.png"]


def test_bad_design_exit_2_one_line(tmp_path, capsys):
    p = tmp_path / "bad.toml"
    p.write_text('duration = 1.0\n[robot]\nwheel_radius = -1\ntrack_width = 0.1\nwheel_speed_max = 1\n')
    assert main(["simulate", "--design", str(p)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "robot.wheel_radius" in err
