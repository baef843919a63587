"""The figures engineers look for, for every built-in plant: numbers of the ``*_data`` halves, what the
``*_plot`` halves draw (limit lines, settling marker, titles, legends off the data) and the files.

Short runs of the built-in designs of the three plants (``default``: kinematic DDWMR, ``dynamic``: dynamic
DDWMR, ``car``), each long enough to settle, so that the settling marker and saturated spans are real ones.
"""

from __future__ import annotations

import dataclasses
import math
import os
import types

import numpy as np
import pytest

from flatdesign.errors import OutputPathError, ParameterError
from flatdesign.report import figures as fg
from flatdesign.report import simulation_figures as sf
from flatdesign.report.outer_loop_figures import criterion2_data, criterion2_plot
from flatdesign.report.robustness_figures import error_envelope_plot, sensitivity_plot
from flatdesign.report.sweep_figures import settling_histogram_data, settling_histogram_plot
from flatdesign.simulation.design import load_design
from flatdesign.simulation.metrics import SETTLING_TOLERANCE_M, simulation_metrics
from flatdesign.simulation.simulator import simulate

#: (design, duration in s): each settles within it; default and car saturate at the start.
RUNS = (("default", 8.0), ("dynamic", 3.0), ("car", 4.0))
#: The unit of each built-in plant's actuators, as the plant describes them.
ACTUATOR_UNITS = {"default": ("rad/s", "rad/s"), "dynamic": ("N m", "N m"), "car": ("m/s", "rad")}
#: The TOML key of the limit of each actuator, in the plant's actuator order.
LIMIT_KEYS = {"default": ("wheel_speed_max", "wheel_speed_max"), "dynamic": ("torque_max", "torque_max"),
              "car": ("speed_max", "steering_max")}
MAGIC = {"png": b"\x89PNG\r\n\x1a\n", "svg": b"<?xml", "pdf": b"%PDF-"}
#: Relative rounding of a span length (sums of sample times).
SPAN_RTOL = 1e-9
#: The path drawn is the error plus the reference: a rounding of the position (m).
PATH_ATOL = 1e-12


@pytest.fixture(scope="module")
def runs():
    out = {}
    for name, duration in RUNS:
        design = dataclasses.replace(load_design(name), duration=duration)
        out[name] = (design, simulate(design))
    return out


@pytest.fixture(scope="module")
def small_sweep():
    from flatdesign.simulation.sweeps import SweepSpec, sweep
    design = load_design("default")
    return design, sweep(design, runs=24, seed=3, spec=SweepSpec(duration=12.0), keep_stride=10, progress=False)


def _hlines(ax):
    """y of every horizontal line drawn across ``ax`` (axhline: two points, same y, x in axes coordinates)."""
    out = []
    for line in ax.get_lines():
        x, y = line.get_xdata(), line.get_ydata()
        if len(y) == 2 and y[0] == y[1] and list(x) == [0, 1]:
            out.append(float(y[0]))
    return sorted(out)


def _vlines(ax):
    out = []
    for line in ax.get_lines():
        x, y = line.get_xdata(), line.get_ydata()
        if len(x) == 2 and x[0] == x[1] and list(y) == [0, 1]:
            out.append(float(x[0]))
    return out



# --------------------------------------------------------------------------- the path in the plane

@pytest.mark.parametrize("name", [n for n, _ in RUNS])
def test_path_figure_draws_the_simulated_position_and_the_reference(runs, name):
    """Fig. 15's plant curve is the plant's own flat output (its state), not the reference moved by the
    error the wrong way; the dashed curve is the reference. Every run starts off the path, so both differ."""
    design, res = runs[name]
    states = list(res.names["state"])
    position = res.state[:, [states.index(c) for c in res.names["flat_output"][:2]]]
    data = sf.trajectory_data(res)
    np.testing.assert_allclose(np.column_stack([data["x"], data["y"]]), position, rtol=0, atol=PATH_ATOL)
    np.testing.assert_array_equal(np.column_stack([data["x_ref"], data["y_ref"]]), res.ref[:, :2])
    assert np.linalg.norm(position[0] - res.ref[0, :2]) > 0.1
    ax = sf.trajectory_plot(data, design=name).axes[0]
    lines = {ln.get_label(): np.column_stack([ln.get_xdata(), ln.get_ydata()]) for ln in ax.get_lines()}
    np.testing.assert_allclose(lines["plant"], position, rtol=0, atol=PATH_ATOL)
    np.testing.assert_allclose(lines["start"], position[:1], rtol=0, atol=PATH_ATOL)
    np.testing.assert_array_equal(lines["reference"], res.ref[:, :2])

def test_the_path_figure_marks_the_waypoints_of_the_reference():
    design = dataclasses.replace(load_design("waypoints"), duration=5.0)
    res = simulate(design)
    data = sf.trajectory_data(res, design)
    points = np.array([p[:2] for p in design.reference.points], dtype=float)
    assert points.shape[0] >= 3
    np.testing.assert_array_equal(data["waypoints"], points)
    lines = {ln.get_label(): ln for ln in sf.trajectory_plot(data, design="waypoints").axes[0].get_lines()}
    np.testing.assert_array_equal(np.column_stack([lines["waypoints"].get_xdata(),
                                                   lines["waypoints"].get_ydata()]), points)
    assert sf.trajectory_data(res)["waypoints"] is None  # without the design, nothing to mark


@pytest.mark.parametrize("name", [n for n, _ in RUNS])
def test_the_angle_figure_draws_every_angle_state(runs, name):
    design, res = runs[name]
    data = sf.rates_data(res, design)
    angles = [s.name for s in design.inner.plant.angles]
    assert data["names"] == tuple(angles) and data["theta"].shape == (res.t.size, len(angles))
    k = list(res.names["state"]).index(angles[0])
    np.testing.assert_allclose(np.cos(data["theta"][:, 0]), np.cos(res.state[:, k]), rtol=0, atol=1e-12)
    # two angles (a heading and a hitch angle): one line each, in both panels, named in the legend
    two = {"t": data["t"], "names": ("theta", "psi"), "theta": np.column_stack([data["theta"][:, 0]] * 2),
           "omega": np.column_stack([data["omega"][:, 0]] * 2)}
    rate_ax, angle_ax = sf.rates_plot(two, design=name).axes[:2]
    assert [ln.get_label() for ln in angle_ax.get_lines()] == ["theta", "psi"]
    assert [ln.get_label() for ln in rate_ax.get_lines()] == ["dtheta/dt", "dpsi/dt"]


# --------------------------------------------------------------------------- actuators against their limits

@pytest.mark.parametrize("name", [n for n, _ in RUNS])
def test_actuator_limit_lines_are_the_plants_limits(runs, name):
    design, res = runs[name]
    data = sf.actuator_data(res, design)
    want = np.array([design.plant.values[k] for k in LIMIT_KEYS[name]])
    np.testing.assert_array_equal(data.high, want)
    np.testing.assert_array_equal(data.low, -want)
    assert data.units == ACTUATOR_UNITS[name] and data.names == design.inner.actuator_names
    np.testing.assert_array_equal(data.commands, res.actuators)
    np.testing.assert_array_equal(data.peak_fraction, np.abs(res.actuators).max(axis=0) / want)
    fig = sf.actuator_plot(data, design=name)
    for ax, lim, unit in zip(fig.axes, want, ACTUATOR_UNITS[name]):
        assert _hlines(ax) == [-lim, lim]
        assert unit in ax.get_ylabel()
    # normalized: commands over their limits, the limit lines at +-1
    norm = sf.actuator_data(res, design, normalized=True)
    np.testing.assert_allclose(norm.commands, res.actuators / want, rtol=0, atol=0)
    for ax in sf.actuator_plot(norm, design=name).axes:
        assert _hlines(ax) == [-1.0, 1.0]


@pytest.mark.parametrize("name", ["default", "car"])
def test_saturated_spans_cover_exactly_the_saturated_samples(runs, name):
    design, res = runs[name]
    data = sf.actuator_data(res, design)
    sat = res.flags[:, 0]
    assert sat.any() and not sat.all()  # a real span to find
    Ts = design.controller.sample_time
    lengths = data.spans[:, 1] - data.spans[:, 0]
    assert math.isclose(lengths.sum(), sat.sum() * Ts, rel_tol=SPAN_RTOL)
    inside = np.any((res.t[:, None] >= data.spans[:, 0] - Ts / 2) & (res.t[:, None] < data.spans[:, 1] - Ts / 2),
                    axis=1)
    np.testing.assert_array_equal(inside, sat)
    # drawn: one shaded collection whose bars are the spans
    ax = sf.actuator_plot(data, design=name).axes[0]
    (bars,) = [c for c in ax.collections if c.get_label() == "saturated"]
    assert len(bars.get_paths()) == len(data.spans)


def test_saturated_spans_edges():
    assert sf.saturated_spans([0.0, 1.0], [False, False], 1.0).shape == (0, 2)
    assert sf.saturated_spans([0.0, 1.0, 2.0], [True] * 3, 1.0).tolist() == [[0.0, 3.0]]
    assert sf.saturated_spans([0.0, 1.0, 2.0], [False, True, False], 1.0).tolist() == [[1.0, 2.0]]
    with pytest.raises(ParameterError, match="saturated: expected 3 samples, got 2"):
        sf.saturated_spans([0.0, 1.0, 2.0], [True, False], 1.0)


# --------------------------------------------------------------------------- |e| on a log scale

@pytest.mark.parametrize("name", [n for n, _ in RUNS])
def test_settling_marker_is_the_metrics_settling_time(runs, name):
    design, res = runs[name]
    data = sf.error_norm_data(res)
    metrics = simulation_metrics(res)
    assert data.settled and metrics["settled"]
    assert data.settling_time_s == metrics["settling_time_s"] > 0
    # the definition itself: the last sample above the band, none after it
    k = data.settling_index
    assert res.t[k] == data.settling_time_s
    assert res.error_norm[k] > SETTLING_TOLERANCE_M
    assert np.all(res.error_norm[k + 1:] <= SETTLING_TOLERANCE_M)
    fig = sf.error_norm_plot(data, design=name)
    ax = fig.axes[0]
    assert ax.get_yscale() == "log"
    assert SETTLING_TOLERANCE_M in _hlines(ax)
    assert _vlines(ax) == [data.settling_time_s]
    (marker,) = [ln for ln in ax.get_lines() if ln.get_marker() == "o"]
    assert marker.get_xdata()[0] == data.settling_time_s and marker.get_ydata()[0] == res.error_norm[k]


def test_unsettled_run_is_marked_not_settled():
    design = dataclasses.replace(load_design("paper"), duration=20.0)  # settles after 120 s
    data = sf.error_norm_data(simulate(design))
    assert not data.settled and data.settling_time_s == data.t[-1]
    labels = [t.get_text() for t in sf.error_norm_plot(data).axes[0].get_legend().get_texts()]
    assert any(t.startswith("not settled within 20 s") for t in labels), labels


# --------------------------------------------------------------------------- titles, legends, files

def _all_figures(runs, small_sweep):
    from flatdesign.simulation.robustness import error_envelope_data, sensitivity_data
    figs = []
    for name, (design, res) in runs.items():
        figs += [(name, sf.trajectory_plot(sf.trajectory_data(res), design=name)),
                 (name, sf.rates_plot(sf.rates_data(res, design), design=name)),
                 (name, sf.errors_plot(sf.errors_data(res), design=name)),
                 (name, sf.actuator_plot(sf.actuator_data(res, design), design=name)),
                 (name, sf.error_norm_plot(sf.error_norm_data(res), design=name)),
                 (name, criterion2_plot(criterion2_data(design.controller.transfer_function,
                                                        order=design.controller.order, n=200), design=name))]
    design, sw = small_sweep
    figs += [("default", error_envelope_plot(error_envelope_data(design, result=sw), design="default")),
             ("default", settling_histogram_plot(settling_histogram_data(sw), design="default")),
             ("default", sensitivity_plot(sensitivity_data(design, n=2, duration=2.0), design="default"))]
    return figs


def test_every_figure_is_titled_with_its_design_and_keeps_its_legends_off_the_axes(runs, small_sweep):
    figs = _all_figures(runs, small_sweep)
    with_legend = 0
    for name, fig in figs:
        assert fig.get_suptitle().startswith(f"{name}: "), fig.get_suptitle()
        fig.canvas.draw()
        legends = [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None] + list(fig.legends)
        with_legend += bool(legends)
        for legend in legends:
            box = legend.get_window_extent()
            for ax in fig.axes:
                if ax.get_label() == "<colorbar>":
                    continue
                assert not box.overlaps(ax.get_window_extent()), (fig.get_suptitle(), ax.get_title())
    assert with_legend == len(figs) - len(runs)  # all but the angle figures, which have one curve per panel


@pytest.mark.parametrize("fmt", ["png", "svg", "pdf"])
def test_write_figures_in_each_format(runs, tmp_path, fmt):
    design, res = runs["car"]
    paths = sf.write_figures(res, design, tmp_path, fmt)
    assert [p.name for p in paths] == [f"{n}.{fmt}" for n in ("fig15_trajectory", "fig16_rates", "fig17_errors",
                                                               "actuators", "error_log")]
    for p in paths:
        assert p.read_bytes()[:len(MAGIC[fmt])] == MAGIC[fmt], p
    assert sorted(os.listdir(tmp_path)) == sorted(p.name for p in paths)  # no temporary file left


def test_bad_format_and_symlink_are_refused(runs, tmp_path):
    design, res = runs["car"]
    with pytest.raises(OutputPathError, match="format: expected one of png, svg, pdf, got 'gif'"):
        sf.write_figures(res, design, tmp_path, "gif")
    target = tmp_path / "elsewhere.png"
    target.write_bytes(b"keep")
    (tmp_path / "link.png").symlink_to(target)
    with pytest.raises(OutputPathError, match="symbolic link"):
        fg.save(fg.new_figure()[0], tmp_path / "link.png")
    assert target.read_bytes() == b"keep"


def test_save_writes_through_the_one_atomic_writer(tmp_path, monkeypatch):
    # a link that appears while the figure is written is refused, as for every atomic write
    target = tmp_path / "elsewhere.png"
    target.write_bytes(b"keep")
    out = tmp_path / "f.png"
    fsync = os.fsync

    def swap_in_a_link(fd):
        out.symlink_to(target)
        fsync(fd)

    monkeypatch.setattr(os, "fsync", swap_in_a_link)
    with pytest.raises(OutputPathError, match="figure: .*f.png: expected a regular file, got a symbolic link"):
        fg.save(fg.new_figure()[0], out)
    assert target.read_bytes() == b"keep"
    assert sorted(os.listdir(tmp_path)) == ["elsewhere.png", "f.png"]


def test_figure_names_skip_what_a_plant_lacks(runs):
    design, _ = runs["default"]
    no_angle = types.SimpleNamespace(inner=types.SimpleNamespace(flat_dimension=2,
                                                                 plant=types.SimpleNamespace(angles=())))
    assert "fig16_rates.png" in sf.figure_names(design)
    assert sf.figure_names(no_angle) == ["fig15_trajectory.png", "fig17_errors.png", "actuators.png",
                                         "error_log.png"]


# --------------------------------------------------------------------------- sweep summary

def test_settling_histogram_counts_are_the_sweeps(small_sweep):
    _, sw = small_sweep
    data = settling_histogram_data(sw, bins=6)
    settled = [r["settling_time_s"] for r in sw.records if r["settled"]]
    assert data.runs == len(sw.records) == 24
    assert data.not_settled == sw.summary()["failed_to_settle"]
    assert int(data.counts.sum()) == len(settled) == data.runs - data.not_settled
    np.testing.assert_array_equal(data.counts, np.histogram(settled, bins=data.edges)[0])
    assert data.edges[0] == 0.0 and data.edges[-1] == max(settled)
    assert data.median_s == np.median(settled)
    fig = settling_histogram_plot(data, design="default")
    heights = [p.get_height() for p in fig.axes[0].patches]
    assert heights == data.counts.tolist()


def test_settling_histogram_leaves_unsettled_runs_out():
    # two runs never settled: their settling time is the duration, which is not a settling time
    records = [{"settling_time_s": 3.0, "settled": True}, {"settling_time_s": 1.0, "settled": True},
               {"settling_time_s": 50.0, "settled": False}, {"settling_time_s": float("nan"), "settled": False}]
    data = settling_histogram_data(types.SimpleNamespace(records=records, trace_t=np.linspace(0, 50, 6)), bins=3)
    assert data.not_settled == 2 and data.counts.tolist() == [0, 1, 1] and data.edges.tolist() == [0, 1, 2, 3]
    assert data.duration_s == 50.0 and data.median_s == 2.0
    with pytest.raises(ParameterError, match="at least one run record"):
        settling_histogram_data(types.SimpleNamespace(records=[]))
