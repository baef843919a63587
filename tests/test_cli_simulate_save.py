"""``flatdesign simulate --save FILE`` (CSV or NPZ) and ``--plot DIR --format``: what is written, that it reads
back exactly, and the one-line errors (exit 2) for a bad name, path or format, before anything runs."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from flatdesign.cli import main
from flatdesign.errors import OutputPathError
from flatdesign.report.timeseries import FLAG_NAMES, read_time_series, time_series, write_time_series
from flatdesign.simulation.design import load_design
from flatdesign.simulation.simulator import simulate

#: The columns of each plant's time series (reference derivative-major up to the relative degree).
COLUMNS = {
    "car": ("t", "p_x", "p_y", "theta", "ref_p_x", "ref_p_y", "ref_p_x_d1", "ref_p_y_d1", "ref_p_x_d2",
            "ref_p_y_d2", "v_cmd", "delta", "prolongation_u") + FLAG_NAMES,
    "dynamic": ("t", "p_x", "p_y", "theta", "v", "omega", "ref_p_x", "ref_p_y", "ref_p_x_d1", "ref_p_y_d1",
                "ref_p_x_d2", "ref_p_y_d2", "ref_p_x_d3", "ref_p_y_d3", "tau_R", "tau_L", "prolongation_f") + FLAG_NAMES,
}
UNITS = {
    "car": ("s", "m", "m", "rad", "m", "m", "m/s", "m/s", "m/s^2", "m/s^2", "m/s", "rad", "m/s", "1", "1", "1"),
    "dynamic": ("s", "m", "m", "rad", "m/s", "rad/s", "m", "m", "m/s", "m/s", "m/s^2", "m/s^2", "m/s^3", "m/s^3",
                "N m", "N m", "N", "1", "1", "1"),
}


def _one_line_error(capsys, *parts):
    cap = capsys.readouterr()
    assert cap.out == "" and cap.err.count("\n") == 1 and "Traceback" not in cap.err, cap.err
    for part in parts:
        assert part in cap.err, cap.err
    return cap.err


def _expected(name):
    design = load_design(name)
    return design, simulate(design)


@pytest.mark.parametrize("name", ["car", "dynamic"])
@pytest.mark.parametrize("ext", ["csv", "npz"])
def test_save_round_trips_the_run(tmp_path, capsys, name, ext):
    path = tmp_path / f"run.{ext}"
    assert main(["simulate", "--design", name, "--json", "--save", str(path)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["saved"] == str(path)
    design, res = _expected(name)
    ts = read_time_series(path)
    assert ts.columns == COLUMNS[name] and ts.units == UNITS[name]
    # every number exactly as simulated (17 significant digits in CSV, binary in NPZ)
    np.testing.assert_array_equal(ts.column("t"), res.t)
    np.testing.assert_array_equal(ts.group("state"), res.state)
    np.testing.assert_array_equal(ts.group("ref"), res.ref)
    np.testing.assert_array_equal(ts.group("actuators"), res.actuators)
    np.testing.assert_array_equal(ts.group("prolongation"), res.prolongation)  # the controller's speed or force
    np.testing.assert_array_equal(ts.group("flags"), np.column_stack([res.flags, res.rejected]).astype(float))
    assert ts.column("saturated").sum() == res.flags[:, 0].sum()
    assert sorted(os.listdir(tmp_path)) == [path.name]  # written atomically: no temporary file left
    if ext == "npz":
        assert (ts.design, ts.plant) == (name, design.model.name)


def test_csv_header_names_columns_and_units(tmp_path):
    design = load_design("car")
    path = write_time_series(tmp_path / "run.csv", time_series(simulate(design), design))
    header, first = path.read_text().splitlines()[:2]
    assert header.startswith("t [s],p_x [m],p_y [m],theta [rad],ref_p_x [m],")
    assert header.endswith(",v_cmd [m/s],delta [rad],prolongation_u [m/s],saturated [1],singular [1],rejected [1]")
    assert first.split(",")[-3:] in (["1", "0", "0"], ["0", "0", "0"])


def test_npz_reads_without_pickles(tmp_path):
    design = load_design("car")
    path = write_time_series(tmp_path / "run.NPZ", time_series(simulate(design), design))
    with np.load(path) as f:  # allow_pickle=False, numpy's default
        assert f["flags"].dtype == bool and f["state"].shape[1] == 3
        assert f["actuators_units"].tolist() == ["m/s", "rad"]


@pytest.fixture
def no_simulation(monkeypatch):
    import flatdesign.simulation.simulator

    def boom(*args, **kwargs):
        raise AssertionError("simulated although the output cannot be written")

    monkeypatch.setattr(flatdesign.simulation.simulator, "simulate", boom)


@pytest.mark.parametrize("bad, shown", [("run.txt", "got '.txt'"), ("run", "got 'no extension'"),
                                        ("run.csv.gz", "got '.gz'")])
def test_save_with_another_extension_is_one_line_exit_2(tmp_path, capsys, no_simulation, bad, shown):
    assert main(["simulate", "--save", str(tmp_path / bad)]) == 2
    _one_line_error(capsys, "save:", "expected a file name ending in .csv or .npz", shown)
    assert os.listdir(tmp_path) == []


def test_save_into_a_missing_directory_or_through_a_link_is_one_line_exit_2(tmp_path, capsys, no_simulation):
    assert main(["simulate", "--save", str(tmp_path / "no" / "run.csv")]) == 2
    _one_line_error(capsys, "save:", "no such directory")
    target = tmp_path / "target.csv"
    target.write_text("keep")
    (tmp_path / "link.csv").symlink_to(target)
    assert main(["simulate", "--save", str(tmp_path / "link.csv")]) == 2
    _one_line_error(capsys, "save:", "symbolic link")
    assert target.read_text() == "keep"


def test_empty_save_or_a_plot_directory_that_is_a_file_is_one_line_naming_it(tmp_path, capsys, no_simulation):
    assert main(["simulate", "--save", ""]) == 2
    _one_line_error(capsys, "save: expected a file path, got an empty string")
    for bad, kind in ((tmp_path / "file", "a regular file"), ("/dev/null", "a character device")):
        if kind == "a regular file":
            bad.write_text("keep")
        assert main(["simulate", "--plot", str(bad)]) == 2
        _one_line_error(capsys, f"plot directory: {bad}: expected a directory, got {kind}")
    assert (tmp_path / "file").read_text() == "keep"


def test_write_time_series_refuses_a_bad_name(tmp_path):
    design = load_design("car")
    with pytest.raises(OutputPathError, match=r"expected a file name ending in \.csv or \.npz"):
        write_time_series(tmp_path / "run.json", time_series(simulate(design), design))


@pytest.mark.parametrize("fmt, magic", [("svg", b"<?xml"), ("pdf", b"%PDF-")])
def test_plot_format(tmp_path, capsys, fmt, magic):
    assert main(["simulate", "--design", "car", "--json", "--plot", str(tmp_path), "--format", fmt]) == 0
    out = json.loads(capsys.readouterr().out)
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == sorted(f"{n}.{fmt}" for n in ("fig15_trajectory", "fig16_rates", "fig17_errors", "actuators",
                                                  "error_log"))
    assert sorted(os.path.basename(p) for p in out["figures"]) == names
    for n in names:
        assert (tmp_path / n).read_bytes()[:len(magic)] == magic


def test_bad_format_is_one_line_exit_2(tmp_path, capsys, no_simulation):
    with pytest.raises(SystemExit) as info:  # argparse's choice check exits from the parser
        main(["simulate", "--plot", str(tmp_path), "--format", "gif"])
    assert info.value.code == 2
    _one_line_error(capsys, "--format", "invalid choice: 'gif'")
    assert main(["simulate", "--format", "pdf"]) == 2
    _one_line_error(capsys, "format: --format pdf needs --plot DIR")
    assert os.listdir(tmp_path) == []


def test_format_choices_are_the_figure_formats():
    import argparse

    from flatdesign.cli import build_parser
    from flatdesign.report.figures import FIGURE_FORMATS

    (commands,) = [a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)]
    (fmt,) = [a for a in commands.choices["simulate"]._actions if a.dest == "format"]
    assert tuple(fmt.choices) == FIGURE_FORMATS
