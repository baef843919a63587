"""The stage packages' faces: every name resolves to its module's object, and importing a face loads nothing heavy.

``flatdesign.symbolic``, ``flatdesign.control``, ``flatdesign.simulation`` and ``flatdesign.export``
re-export the entry points a user calls (``from flatdesign.simulation import load_design, simulate``)
through :func:`flatdesign.facade.lazy_names`: a table ``{name: "module:attribute"}`` read on first use.
"""

import importlib
import json
import pathlib
import pkgutil
import subprocess
import sys

import pytest

from flatdesign.facade import lazy_names

FACADES = ("flatdesign.symbolic", "flatdesign.control", "flatdesign.simulation", "flatdesign.export")
HEAVY = ("sympy", "casadi", "numpy", "scipy", "control", "matplotlib")
#: Names the brief of the faces promises (README "Python API").
PROMISED = {
    "flatdesign.simulation": {"load_design", "simulate", "sweep", "SweepSpec", "bound", "plan"},
    "flatdesign.control": {"pid_from_natural_frequency", "certify", "certify_sampled", "discretize"},
    "flatdesign.symbolic": {"FlatPlant", "PlantModel", "derive", "derive_model", "verify"},
    "flatdesign.export": {"export_c", "CController", "run_pil"},
}
#: The one name of a face that is not its attribute's own name (``flatdesign bound`` computes it).
ALIASES = {("flatdesign.simulation", "bound"): "minimum_time"}


def _table(facade):
    return importlib.import_module(facade)._NAMES


def _cases():
    return [(facade, name) for facade in FACADES for name in _table(facade)]


@pytest.mark.parametrize("facade, name", _cases(), ids=lambda v: v.rsplit(".", 1)[-1])
def test_every_name_resolves_to_its_modules_object(facade, name):
    module_name, attribute = _table(facade)[name].split(":")
    package = importlib.import_module(facade)
    assert module_name.startswith(facade + "."), f"{facade}.{name} reaches outside its stage: {module_name}"
    assert attribute == ALIASES.get((facade, name), name), f"{facade}.{name} is {attribute}: another object"
    assert getattr(package, name) is getattr(importlib.import_module(module_name), attribute)
    assert getattr(package, name) is getattr(package, name)


@pytest.mark.parametrize("facade", FACADES)
def test_all_and_dir_list_the_table_and_promised_names_are_there(facade):
    package = importlib.import_module(facade)
    assert package.__all__ == list(package._NAMES)
    assert set(package.__all__) <= set(dir(package))
    assert PROMISED[facade] <= set(package.__all__)
    with pytest.raises(AttributeError, match=rf"module '{facade}' has no attribute 'no_such_name'"):
        package.no_such_name  # noqa: B018


@pytest.mark.parametrize("facade", FACADES)
def test_no_face_name_is_a_submodule_name(facade):
    """A submodule, once imported, is an attribute of its package: it would shadow a name of the same spelling."""
    folder = pathlib.Path(importlib.import_module(facade).__file__).parent
    submodules = {info.name for info in pkgutil.iter_modules([str(folder)])}
    assert not submodules & set(_table(facade)), submodules & set(_table(facade))


@pytest.mark.parametrize("facade", FACADES)
def test_importing_a_face_imports_no_heavy_library_until_a_name_is_used(facade):
    name = {"flatdesign.symbolic": "derive_model", "flatdesign.control": "certify",
            "flatdesign.simulation": "simulate", "flatdesign.export": "export_c"}[facade]
    code = (f"import sys, json\nimport {facade} as face\n"
            f"before = [m for m in {HEAVY!r} if m in sys.modules]\n"
            f"names = dir(face) and face.__all__\n"
            f"from {facade} import {name}\n"
            f"after = [m for m in {HEAVY!r} if m in sys.modules]\n"
            "print(json.dumps([before, after]))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    before, after = json.loads(out.stdout)
    assert before == []
    assert after, f"{facade}.{name} loaded no heavy library: the check above would see nothing either"


@pytest.mark.parametrize("facade", FACADES)
def test_a_submodule_is_still_imported_by_from_import(facade):
    """In a fresh process, where the submodule is not imported yet: the face answers AttributeError, then the import runs."""
    folder = pathlib.Path(importlib.import_module(facade).__file__).parent
    submodule = sorted(info.name for info in pkgutil.iter_modules([str(folder)]))[0]
    code = f"from {facade} import {submodule}\nprint({submodule}.__name__)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == f"{facade}.{submodule}"


def test_a_malformed_table_entry_is_refused():
    with pytest.raises(ValueError, match="expected 'module:attribute'"):
        lazy_names("flatdesign", {"x": "flatdesign.errors.describe"})
