"""A chain of prolongations (a speed prolonged twice) through every stage, from a user's plant file.

``tests/plants/jerk_unicycle.py`` prolongs the speed ``v`` into ``s`` (rate ``a``) and that rate into
``a_s`` (rate ``j``, the jerk). The design file names the plant file; every stage runs as a user
would run it: derive, check, simulate, the sweep kernel, bound, plan, the C export (software in the
loop) and the ARM build in QEMU (processor in the loop).
"""

import dataclasses
import shutil
from pathlib import Path

import numpy as np
import pytest
import sympy as sp
from export_helpers import pil_against_host
from plants import cli_json, user_folder

from flatdesign.cli import main
from flatdesign.errors import PlantDescriptionError
from flatdesign.export import pil
from flatdesign.export.c_runtime import CController
from flatdesign.simulation.design import load_design
from flatdesign.simulation.metrics import simulation_metrics
from flatdesign.simulation.simulator import simulate
from flatdesign.symbolic.plant import Prolongation

PLANT = Path(__file__).resolve().parent / "plants" / "jerk_unicycle.py"
SIL_TOLERANCE = 1e-9   # m, as tests/test_c_sil.py
SPEED = 0.3            # m/s, the reference's speed
DESIGN = f'''name = "jerk"
description = "a twice-prolonged speed on the 1.5 m circle"
duration = 20.0
[plant]
file = "jerk_unicycle.py"
speed_max = 1.0
turn_rate_max = 2.0
[reference]
type = "circle"
radius = 1.5
speed = {SPEED}
[controller]
type = "chain"
gains = [61.49, 34.15, 7.531]
sample_time = 0.01
[initial]
position = [1.5, -0.3]
heading = 1.5707963267948966
speed = {SPEED}
acceleration = 0.05
'''


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    """The user's folder: the plant file beside the design file that names it."""
    yield from user_folder(tmp_path_factory, "jerk_unicycle.py", "jerk.toml", DESIGN)


@pytest.fixture(scope="module")
def design(folder):
    return load_design(folder / "jerk.toml")


@pytest.fixture(scope="module")
def run(design):
    return simulate(design)


def test_the_chain_derives_and_proves(folder, capsys):
    out = cli_json(capsys, "derive", "--plant-file", str(folder / PLANT.name))
    assert out["plant"] == "jerk_unicycle" and all(out["verified"].values())
    assert out["relative_degrees"] == [3, 3]


def test_only_the_states_that_carry_a_plant_input_are_bounded_by_the_actuators(design):
    """``a_s`` carries ``a``, an input the first prolongation created: no actuator limit bounds it."""
    loop = design.inner
    assert {str(k): str(u) for k, u in loop.carried_inputs.items()} == {"s": "v", "w": "omega"}
    assert {str(k): b for k, b in design.controller_bounds().items()} == {"s": 1.0, "w": 2.0}
    assert [str(z) for z in loop.prolongation_states] == ["s", "a_s", "w"]


def test_the_chain_is_certified_and_settles_within_its_limits(folder, run, capsys):
    out = cli_json(capsys, "check", "--design", str(folder / "jerk.toml"))
    assert out["certified"] and out["continuous"]["criterion1"] and out["continuous"]["criterion2"]
    m = simulation_metrics(run)
    assert m["settled"] and m["actuator_limit_respected"]
    # every link of the chain ends on the circle's own values: speed, along-path acceleration 0, turn rate
    index = {name: i for i, name in enumerate(run.names["prolongation"])}
    final = run.prolongation[-1]
    assert final[index["s"]] == pytest.approx(SPEED, abs=1e-6)
    assert final[index["a_s"]] == pytest.approx(0.0, abs=1e-6)
    assert final[index["w"]] == pytest.approx(SPEED / 1.5, abs=1e-6)
    assert run.prolongation[0, index["a_s"]] == pytest.approx(0.05)  # [initial] acceleration reached a_s


@pytest.mark.skipif(not shutil.which("cc"), reason="no C compiler")
def test_the_exported_c_reproduces_the_simulator(design, run):
    c = simulate(design, controller=CController(design))
    assert np.max(np.abs(c.state - run.state)) <= SIL_TOLERANCE
    assert np.array_equal(c.flags, run.flags)


def test_the_sweep_kernel_bound_and_plan_take_the_chain(folder, run, capsys, tmp_path):
    design_file = str(folder / "jerk.toml")
    sweep = cli_json(capsys, "sweep", "--design", design_file, "--runs", "8", "--workers", "1")
    assert sweep["runs"] == 8 and sweep["failed_to_settle"] == 0 and sweep["diverged"] == 0
    bound = cli_json(capsys, "bound", "--design", design_file, "--intervals", "20")
    assert bound["converged"] and 0 < bound["min_time_s"] < simulation_metrics(run)["settling_time_s"]
    assert main(["plan", "--design", design_file]) == 0
    printed = capsys.readouterr().out
    assert "# start at rest at [1.5, 0] m (direction of travel 1.5708 rad)" in printed  # not [1.5, -2.9e-38]: float noise
    table = printed[printed.index("[reference]"):]   # the design-ready table plan prints
    plan = folder / "planned.toml"
    plan.write_text(DESIGN[:DESIGN.index("[reference]")] + table + "\n" + DESIGN[DESIGN.index("[controller]"):])
    planned = load_design(plan)
    assert planned.model.name == "jerk_unicycle" and simulation_metrics(simulate(planned))["settled"]


PIL_REASON = pil.missing_tools()


@pytest.mark.skipif(PIL_REASON is not None, reason=f"PIL tools missing: {PIL_REASON}")
def test_the_arm_build_in_qemu_matches_the_host(design, tmp_path):
    result = pil_against_host(design, tmp_path / "c", duration_s=10)
    assert result.comparison.within_tolerance and result.comparison.tolerance_m == pil.DOUBLE_POSITION_TOL_M
    assert result.pil.summary["samples"] == 1001


@pytest.mark.parametrize("links, message", [
    # the second link prolongs a symbol no earlier link created and the plant does not take
    (lambda pu: (Prolongation(pu.v, pu.s, pu.a), Prolongation(sp.Symbol("q", real=True), pu.a_s, pu.j),
                 Prolongation(pu.omega, pu.w, pu.alpha)),
     r"^FlatPlant.prolongations\[1\]: q is not an input at that stage \(inputs are \[a, omega\]\)$"),
    # a chain out of order: the rate a is prolonged before the link that creates it
    (lambda pu: (Prolongation(pu.a, pu.a_s, pu.j), Prolongation(pu.v, pu.s, pu.a),
                 Prolongation(pu.omega, pu.w, pu.alpha)),
     r"^FlatPlant.prolongations\[0\]: a is not an input at that stage \(inputs are \[v, omega\]\)$"),
])
def test_a_chain_that_does_not_start_at_a_plant_input_is_refused_when_described(links, message):
    from plants import jerk_unicycle as pu
    with pytest.raises(PlantDescriptionError, match=message):
        dataclasses.replace(pu.plant(), prolongations=links(pu))
