"""The layout shows the split: generic stages import only downward, and no plant is named in them.

Stages, lowest first (README "Architecture"): the utilities (errors, validation, files, jsonio, limits,
compile_cache), symbolic (description, derivation, proofs, CasADi), control, simulation, export,
report, and the command line. The plants (flatdesign/plants/) describe themselves with the
symbolic stage; generic code reaches them only through the registry `flatdesign.plants`.
"""

import ast
import pathlib
import re

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1] / "flatdesign"
UTILITIES = {"errors", "validation", "files", "jsonio", "limits", "compile_cache", "__init__", "__version__"}
LAYERS = {"symbolic": 1, "control": 2, "simulation": 3, "export": 4, "report": 5, "commands": 6, "cli": 6,
          "__main__": 6}
PLANT_NAMES = re.compile(r"\b(ddwmr\w*|car|turtlebot\w*)\b", re.IGNORECASE)


def _stage(module: str):
    """``flatdesign.<stage>...`` -> (stage name, layer); utilities are layer 0, the registry 1."""
    parts = module.split(".")
    if parts[0] != "flatdesign":
        return None
    if len(parts) == 1 or parts[1] in UTILITIES:
        return ("utility", 0)
    if parts[1] == "plants":
        return ("plants", 1) if len(parts) == 2 else ("plant", None)
    return (parts[1], LAYERS[parts[1]])


def _generic_modules():
    for path in sorted(ROOT.rglob("*.py")):
        rel = path.relative_to(ROOT)
        if rel.parts[0] != "plants":
            yield path, "flatdesign." + ".".join(rel.with_suffix("").parts)


def _imports(path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.lineno, node.module
            for alias in node.names:  # `from flatdesign import plants` names a module too
                yield node.lineno, f"{node.module}.{alias.name}"


@pytest.mark.parametrize("path, module", list(_generic_modules()), ids=lambda v: str(v)[-40:])
def test_generic_modules_import_only_downward_and_no_plant(path, module):
    own = _stage(module)
    for line, target in _imports(path):
        stage = _stage(target)
        if stage is None or target.split(".")[1:2] == ["__version__"]:
            continue
        name, layer = stage
        assert name != "plant", f"{module}:{line} imports the plant module {target}; use flatdesign.plants.get"
        if layer is not None and own[1] is not None and stage[0] not in ("utility",):
            assert layer <= own[1], f"{module}:{line} imports {target}, a higher stage"


@pytest.mark.parametrize("path, module", list(_generic_modules()), ids=lambda v: str(v)[-40:])
def test_no_plant_is_named_in_a_generic_module(path, module):
    hits = [f"{i}: {line.strip()}" for i, line in enumerate(path.read_text().splitlines(), 1)
            if PLANT_NAMES.search(line)]
    assert not hits, f"{module} names a plant:\n" + "\n".join(hits[:10])


def test_each_plant_is_one_file_found_by_its_name():
    from flatdesign import plants
    for name in plants.BUILTIN_PLANTS:
        assert (ROOT / "plants" / f"{name}.py").is_file()
        assert plants.get(name).name == name
