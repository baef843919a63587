"""Plants defined by the tests only: each one file with a ``MODEL``, as a user would write it."""

import shutil
from pathlib import Path

from flatdesign import registry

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
