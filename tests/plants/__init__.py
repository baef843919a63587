"""Plants defined by the tests only: each one file with a ``MODEL``, as a user would write it."""

import json
import shutil
from pathlib import Path

from flatdesign import registry
from flatdesign.cli import main

FOLDER = Path(__file__).resolve().parent


def user_folder(tmp_path_factory, plant_file: str, design_name: str, design_text: str):
    """A user's folder: the plant file beside the design file that names it (a generator for a fixture).

    The plant's registration is undone afterwards, so other modules see the registry as it was.
    """
    robots = tmp_path_factory.mktemp("robots")
    shutil.copyfile(FOLDER / plant_file, robots / plant_file)
    (robots / design_name).write_text(design_text)
    yield robots
    name = Path(plant_file).stem
    if name in registry.names():
        registry.unregister(name)


def hover_design(description: str, descent_max: float = 5.0, lift_max: float = 8.0) -> str:
    """The design file of ``hover_mass.py`` the tests share: a 1 m circle at 0.5 m/s, started 4 m above it.

    The free fall at the start reaches about 4.55 m/s downwards: within ``descent_max = 5``.
    """
    return f'''name = "hover"
description = "{description}"
duration = 12.0
[plant]
file = "hover_mass.py"
mass = 0.5
drag = 0.1
gravity = 9.81
side_force_max = 1.0
lift_max = {lift_max}
climb_max = 2.0
descent_max = {descent_max}
frame_force_max = 9.0
[reference]
type = "circle"
radius = 1.0
speed = 0.5
[controller]
type = "poles"
pole = 2.0
integral = true
sample_time = 0.01
[initial]
position = [1.0, 4.0]
'''


def cli_json(capsys, *argv, code=0):
    """Run the CLI with ``--json``, check its exit status, and return what it printed."""
    assert main([*argv, "--json"]) == code
    return json.loads(capsys.readouterr().out)
