"""A plant file is a first-class input: named from a design file or the CLI, through every stage.

The user's folder holds ``user_puck.py`` (the point mass of tests/plants/, under a name of its own) and
``puck.toml`` with ``[plant] file = "user_puck.py"``; the commands run from another directory, with no
launcher and nothing registered beforehand.
"""

import json
import stat
import sys
import tomllib
from pathlib import Path

import pytest

from flatdesign import registry
from flatdesign.cli import main
from flatdesign.control.inner_loop import inner_loop
from flatdesign.errors import DesignFileError, PlantFileError
from flatdesign.simulation.design import load_design

POINT_MASS = Path(__file__).resolve().parent / "plants" / "point_mass.py"
NAME = "user_puck"

DESIGN = f'''name = "puck"
duration = 12.0
[plant]
file = "{NAME}.py"
mass = 0.5
drag = 0.1
force_max = 0.5
[reference]
type = "line"
speed = 0.2
[controller]
type = "poles"
pole = 2.0
sample_time = 0.01
[initial]
position = [0.0, 0.3]
'''


def _plant_text(name=NAME, extra=""):
    return POINT_MASS.read_text().replace('"point_mass"', f'"{name}"') + extra


@pytest.fixture
def folder(tmp_path, monkeypatch):
    """A user's folder with a plant file and a design naming it; the working directory elsewhere."""
    robots = tmp_path / "robots"
    robots.mkdir(mode=0o755)
    (robots / f"{NAME}.py").write_text(_plant_text())
    (robots / "puck.toml").write_text(DESIGN)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    yield robots
    for name in (NAME, "other_puck"):
        if name in registry.names():
            registry.unregister(name)


def _json(capsys):
    return json.loads(capsys.readouterr().out)


def test_a_design_file_names_its_plant_file_relative_to_itself(folder, capsys):
    design = str(folder / "puck.toml")
    assert NAME not in registry.names()
    assert main(["simulate", "--design", design, "--json"]) == 0
    out = _json(capsys)
    assert out["plant"] == NAME and out["settled"] and out["actuator_names"] == ["F_x", "F_y"]
    assert main(["check", "--design", design, "--json"]) == 0
    assert _json(capsys)["certified"] is True
    assert main(["bound", "--design", design, "--intervals", "16", "--json"]) == 0
    assert _json(capsys)["converged"] is True
    assert main(["sweep", "--design", design, "--runs", "4", "--duration", "4", "--json"]) == 0
    assert _json(capsys)["runs"] == 4
    assert main(["export-c", "--design", design, "--out", str(folder / "c")]) == 0
    header = (folder / "c" / "flatdesign_controller.h").read_text()
    assert f'plant "{NAME}"' in header
    capsys.readouterr()


def test_derive_and_a_design_naming_the_plant_take_plant_file(folder, capsys):
    plant = str(folder / f"{NAME}.py")
    assert main(["derive", "--plant-file", plant, "--json"]) == 0
    out = _json(capsys)
    assert out["plant"] == NAME and all(out["verified"].values())
    by_name = folder / "by_name.toml"
    by_name.write_text(DESIGN.replace(f'file = "{NAME}.py"', f'model = "{NAME}"'))
    registry.unregister(NAME)
    assert main(["simulate", "--design", str(by_name), "--plant-file", plant, "--json"]) == 0
    assert _json(capsys)["plant"] == NAME
    registry.unregister(NAME)
    # without the file, the name is unknown and the message says how to name a plant file
    assert main(["simulate", "--design", str(by_name)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"got {NAME!r}" in err and '[plant] file = "my_plant.py"' in err
    assert "--plant-file" in err
    # --plant and --plant-file must agree
    assert main(["derive", "--plant-file", plant, "--plant", "car"]) == 2
    assert "--plant: expected the plant of --plant-file" in capsys.readouterr().err


def test_the_file_runs_once_and_its_model_is_the_registered_one(folder):
    counter = folder / "count.txt"
    plant = folder / "counted.py"
    plant.write_text(_plant_text(extra=f"\nwith open({str(counter)!r}, 'a') as _f:\n    _f.write('x')\n"))
    model = registry.load_file(plant)
    assert registry.load_file(plant) is model and registry.get(NAME) is model
    assert counter.read_text() == "x"
    source = registry.source_of(model)
    assert source.path == str(plant.resolve()) and source.data == plant.read_bytes()
    assert registry.source_of(registry.get("car")) is None


def test_a_design_with_a_plant_file_round_trips_through_the_writer(folder):
    from flatdesign.simulation.design import design_from_dict, load_design
    from flatdesign.simulation.design_file import dump_design
    design = load_design(str(folder / "puck.toml"))
    text = dump_design(design)
    table = tomllib.loads(text)["plant"]
    assert table["file"] == str((folder / f"{NAME}.py").resolve()) and "model" not in table
    assert design_from_dict(tomllib.loads(text)) == design


def test_an_edited_plant_file_is_another_sweep(folder):
    """The file's bytes are part of the fingerprint: records of the old file are not resumed by the new one."""
    from flatdesign.simulation import sweeps as mc
    from flatdesign.simulation.design import load_design
    spec = mc.SweepSpec(duration=2.0)
    before = mc.design_fingerprint(load_design(str(folder / "puck.toml")), spec)
    registry.unregister(NAME)
    edited = folder / "edited"
    edited.mkdir(mode=0o755)
    (edited / f"{NAME}.py").write_text(_plant_text(extra="\n# tuned drag range\n"))
    (edited / "puck.toml").write_text(DESIGN)
    after = mc.design_fingerprint(load_design(str(edited / "puck.toml")), spec)
    assert before != after


BAD_FILES = {
    "no MODEL": ("x = 1\n", r"expected a file that defines MODEL = PlantModel\(\.\.\.\), got none"),
    "raises": ("import math\n\n\nraise RuntimeError('no torque table')\n",
               r", line 4: raised RuntimeError: no torque table"),
    "syntax": ("MODEL = (\n", r", line 1: raised SyntaxError"),
    "not a model": ("MODEL = 42\n", r"expected MODEL to be a PlantModel, got 42 \(int\)"),
    "built-in name": (None, r"MODEL.name 'car' is a built-in plant's"),
    "exits": ("import sys\nsys.exit(3)\n", r"raised SystemExit: 3"),
}


@pytest.mark.parametrize("case", BAD_FILES)
def test_a_bad_plant_file_is_one_line_exit_2_and_nothing_written(folder, capsys, case):
    text, needle = BAD_FILES[case]
    plant = folder / "bad.py"
    plant.write_text(_plant_text(name="car") if text is None else text)
    with pytest.raises(PlantFileError, match=needle):
        registry.load_file(plant)
    (folder / "bad.toml").write_text(DESIGN.replace(f'"{NAME}.py"', '"bad.py"'))
    out = folder / "c"
    assert main(["export-c", "--design", str(folder / "bad.toml"), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("flatdesign export-c: error: plant.file: ") and "Traceback" not in err
    assert not out.exists()
    assert main(["derive", "--plant-file", str(plant)]) == 2
    assert capsys.readouterr().err.startswith("flatdesign derive: error: --plant-file: ")


def test_a_missing_plant_file_and_model_with_file_are_refused(folder, capsys):
    from flatdesign.simulation.design import load_design
    (folder / "missing.toml").write_text(DESIGN.replace(f'"{NAME}.py"', '"nowhere.py"'))
    with pytest.raises(DesignFileError, match=r"^plant.file: .*nowhere.py: no such file$"):
        load_design(str(folder / "missing.toml"))
    (folder / "both.toml").write_text(DESIGN.replace("[plant]\n", '[plant]\nmodel = "car"\n'))
    with pytest.raises(DesignFileError, match=r"^plant: expected either model .* or file .*, got both"):
        load_design(str(folder / "both.toml"))
    (folder / "empty.toml").write_text(DESIGN.replace(f'"{NAME}.py"', '""'))
    with pytest.raises(DesignFileError, match=r"^plant.file: expected the path of a Python file"):
        load_design(str(folder / "empty.toml"))
    assert main(["derive", "--plant-file", str(folder)]) == 2
    assert "expected a regular file, got a directory" in capsys.readouterr().err


@pytest.mark.parametrize("where", ["file", "directory"])
def test_a_plant_file_others_can_write_is_refused(folder, where):
    """Its code runs as you: like a compile cache, a file (or folder) others can change is not run."""
    plant = folder / f"{NAME}.py"
    target = plant if where == "file" else folder
    target.chmod(stat.S_IMODE(target.stat().st_mode) | stat.S_IWOTH)
    try:
        with pytest.raises(PlantFileError, match=r"refused: its code would run as you, and it is writable by others"):
            registry.load_file(plant)
    finally:
        target.chmod(stat.S_IMODE(target.stat().st_mode) & ~stat.S_IWOTH)
    assert registry.load_file(plant).name == NAME


def test_two_files_cannot_define_one_plant(folder):
    registry.load_file(folder / f"{NAME}.py")
    other = folder / "other.py"
    other.write_text(_plant_text(extra="\n# another version\n"))
    with pytest.raises(PlantFileError, match=r"plant 'user_puck' is already loaded from another file"):
        registry.load_file(other)


def test_an_installed_package_offers_plants_through_its_entry_point(tmp_path, monkeypatch):
    import importlib
    site = tmp_path / "site"
    (site / "puck_plants-1.0.dist-info").mkdir(parents=True)
    (site / "puck_plants-1.0.dist-info" / "METADATA").write_text("Metadata-Version: 2.1\nName: puck-plants\n"
                                                                  "Version: 1.0\n")
    (site / "puck_plants-1.0.dist-info" / "entry_points.txt").write_text(
        f"[{registry.ENTRY_POINT_GROUP}]\ninstalled_puck = installed_puck_module\n")
    (site / "installed_puck_module.py").write_text(_plant_text(name="installed_puck"))
    monkeypatch.syspath_prepend(str(site))
    importlib.invalidate_caches()
    try:
        assert "installed_puck" in registry.names()
        assert "installed_puck_module" not in sys.modules  # listed by name, imported only when asked for
        model = registry.get("installed_puck")
        assert model.name == "installed_puck" and registry.get("installed_puck") is model
    finally:
        if "installed_puck" in registry.names():
            registry.unregister("installed_puck")
        sys.modules.pop("installed_puck_module", None)


def test_dask_workers_run_a_plant_file_they_never_saw(folder):
    """The task carries the plant as the kernel's C: a worker process without the file gives the local records."""
    pytest.importorskip("distributed")
    from dask.distributed import LocalCluster

    from flatdesign.simulation import sweeps as mc
    from flatdesign.simulation.design import load_design
    design = load_design(str(folder / "puck.toml"))
    spec = mc.SweepSpec(duration=3.0)
    local = mc.sweep(design, runs=6, seed=2, spec=spec, progress=False)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=":0",
                      silence_logs=50) as lc:
        remote = mc.sweep(design, runs=6, seed=2, spec=spec, scheduler=lc.scheduler_address, batch=3, progress=False)
    assert json.dumps(remote.records) == json.dumps(local.records)


def test_the_sweep_summary_names_what_each_spread_acts_on_in_the_plants_words(folder, capsys):
    assert main(["sweep", "--design", str(folder / "puck.toml"), "--runs", "4", "--workers", "1"]) == 0
    out = capsys.readouterr().out.splitlines()
    line = next(ln for ln in out if ln.startswith("  spreads: "))
    assert line.startswith("  spreads: position 0.3 m on p_x, p_y, angles 0.5 rad on no angle state, "
                           "parameters +-0.1 on mass, drag, ")
    assert "duration the design's 12 s" in line and "heading" not in line
    # the disturbance acts on the commands, the flat output's highest derivative, in its unit
    degree = inner_loop(load_design(folder / "puck.toml").model).order
    assert "disturbance 0.02 on the commands " in line and f"(m/s^{degree})" in line
    energy = next(ln for ln in out if ln.strip().startswith("actuator_energy"))
    assert energy.endswith("^2 s") and "N" in energy  # the puck's thrusts, in N
