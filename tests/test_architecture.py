"""The layout shows the split: stages import only downward, no module imports itself back, no plant is named.

Generic modules also speak no plant's vocabulary: the DDWMR's words (``wheel``, ``pose``) are its own,
the stages say states, actuators and prolongation states.

Stages, lowest first (README "Architecture"): the utilities (errors, validation, files, jsonio, limits, memo,
facade, compile_cache), symbolic (description, derivation, proofs, CasADi), the plant registry, control,
simulation, export, report, and the command line. The plants (flatdesign/plants/) are leaves above
them all: they describe themselves with the stages below, and nothing imports them but the
registry, by dotted path. Every import counts, a function's own included.
"""

import ast
import io
import pathlib
import re
import tokenize

import pytest

from flatdesign import registry

ROOT = pathlib.Path(__file__).resolve().parents[1] / "flatdesign"
UTILITIES = {"errors", "validation", "files", "jsonio", "limits", "memo", "facade", "compile_cache", "__init__",
             "__version__"}
LAYERS = {"symbolic": 1, "registry": 2, "control": 3, "simulation": 4, "export": 5, "report": 6, "commands": 7,
          "cli": 7, "__main__": 7}
PLANTS_LAYER = 8  # leaves: above every stage, imported by none
#: The built-in plants' names, as words: ``car`` and ``ddwmr``, also ``ddwmr_dynamic`` or ``ddwmr_article``.
PLANT_NAMES = re.compile(r"\b(?:" + "|".join(map(re.escape, registry.BUILTIN_PLANTS)) + r")(?:_\w+)?\b", re.IGNORECASE)

#: The DDWMR's words, as whole words in any case (``grep -iw``): never in a generic module's text.
PLANT_VOCABULARY = re.compile(r"\b(?:wheels?|poses?)\b", re.IGNORECASE)
#: ... nor as a part of an identifier (``python_wheels``, ``pose0``), split at ``_`` and digits.
VOCABULARY_PARTS = {"wheel", "wheels", "pose", "poses"}


def _module_name(path: pathlib.Path) -> str:
    parts = path.relative_to(ROOT.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {_module_name(p): p for p in sorted(ROOT.rglob("*.py"))}


def _stage(module: str):
    """``flatdesign.<stage>...`` -> (stage name, layer); utilities are layer 0, the plants the top."""
    parts = module.split(".")
    if parts[0] != "flatdesign":
        return None
    if len(parts) == 1 or parts[1] in UTILITIES:
        return ("utility", 0)
    if parts[1] == "plants":
        return ("plants", PLANTS_LAYER)
    return (parts[1], LAYERS[parts[1]])


def _imports(path):
    """``(line, module)`` of every import of ``path``: ``from a import b`` gives ``a.b`` where that is a module."""
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            subs = [f"{node.module}.{a.name}" for a in node.names if f"{node.module}.{a.name}" in MODULES]
            yield from ((node.lineno, s) for s in subs)
            if len(subs) < len(node.names):
                yield node.lineno, node.module


def _generic_modules():
    for module, path in MODULES.items():
        if _stage(module)[0] != "plants":
            yield path, module


@pytest.mark.parametrize("path, module", list(_generic_modules()), ids=lambda v: str(v)[-40:])
def test_generic_modules_import_only_downward_and_no_plant(path, module):
    own = _stage(module)
    for line, target in _imports(path):
        stage = _stage(target)
        if stage is None or target.split(".")[1:2] == ["__version__"]:
            continue
        name, layer = stage
        assert name != "plants", f"{module}:{line} imports {target}; reach a plant through flatdesign.registry.get"
        if name != "utility":
            assert layer <= own[1], f"{module}:{line} imports {target}, a higher stage"


def test_the_registry_imports_nothing_above_symbolic():
    stages = {_stage(target)[0] for _, target in _imports(MODULES["flatdesign.registry"]) if _stage(target)}
    assert stages <= {"utility", "symbolic"}, stages


@pytest.mark.parametrize("path, module", [(p, m) for m, p in MODULES.items() if _stage(m)[0] == "plants"],
                         ids=lambda v: str(v)[-40:])
def test_a_plant_imports_only_stages_and_its_own_modules(path, module):
    parts = module.split(".")
    own = ".".join(parts[:3])  # flatdesign.plants.<plant>
    for line, target in _imports(path):
        if _stage(target) and _stage(target)[0] == "plants" and module != "flatdesign.plants":
            assert target == own or target.startswith(own + "."), f"{module}:{line} imports another plant, {target}"


def test_no_module_imports_itself_back():
    """No circle of imports among the package's modules (Tarjan's strongly connected components)."""
    graph = {m: {t for _, t in _imports(p) if t in MODULES and t != m} for m, p in MODULES.items()}
    index, low, stack, on_stack, circles = {}, {}, [], set(), []

    def visit(node):
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for nxt in graph[node]:
            if nxt not in index:
                visit(nxt)
                low[node] = min(low[node], low[nxt])
            elif nxt in on_stack:
                low[node] = min(low[node], index[nxt])
        if low[node] == index[node]:
            component = []
            while True:
                top = stack.pop()
                on_stack.discard(top)
                component.append(top)
                if top == node:
                    break
            if len(component) > 1:
                circles.append(sorted(component))

    for node in graph:
        if node not in index:
            visit(node)
    assert not circles, f"import circles: {circles}"


@pytest.mark.parametrize("path, module", list(_generic_modules()), ids=lambda v: str(v)[-40:])
def test_no_plant_is_named_in_a_generic_module(path, module):
    hits = [f"{i}: {line.strip()}" for i, line in enumerate(path.read_text().splitlines(), 1)
            if PLANT_NAMES.search(line) and module != "flatdesign.registry"]
    assert not hits, f"{module} names a plant:\n" + "\n".join(hits[:10])


def _vocabulary(text: str) -> list:
    """``line: text`` of every DDWMR word in ``text``: in prose, comments and strings, or in an identifier."""
    hits = [f"{i}: {line.strip()}" for i, line in enumerate(text.splitlines(), 1) if PLANT_VOCABULARY.search(line)]
    for tok in tokenize.generate_tokens(io.StringIO(text).readline):
        if tok.type == tokenize.NAME and VOCABULARY_PARTS & set(re.split(r"[_\d]+", tok.string.lower())):
            hits.append(f"{tok.start[0]}: identifier {tok.string}")
    return hits


@pytest.mark.parametrize("path, module", list(_generic_modules()), ids=lambda v: str(v)[-40:])
def test_no_plant_vocabulary_in_a_generic_module(path, module):
    hits = _vocabulary(path.read_text())
    assert not hits, f"{module} speaks the DDWMR's words (say state, actuator, prolongation):\n" + "\n".join(hits[:10])


@pytest.mark.parametrize("text", ['"""Older name of states (poses of a robot)."""', "# the Wheel speeds",
                                  "x = result.pose", "python_wheels = 1", "s.pose0", "def wheel_speed(): pass"])
def test_the_vocabulary_check_sees_each_form(text):
    assert _vocabulary(text + "\n")


def test_the_vocabulary_check_leaves_other_words_alone():
    assert not _vocabulary('"""The purpose: compose, transpose, a wheelbase, wheel_radius in a string."""\n'
                           'states = actuators = {"wheel_radius": 1}\n')


def test_each_plant_is_found_by_its_name_and_the_plants_hold_only_plants():
    for name in registry.BUILTIN_PLANTS:
        assert registry.BUILTIN_MODULES[name] == f"flatdesign.plants.{name}"
        assert f"flatdesign.plants.{name}" in MODULES
        assert registry.get(name).name == name
    entries = {p.stem for p in (ROOT / "plants").iterdir() if p.name != "__init__.py" and p.name != "__pycache__"
               and (p.suffix == ".py" or (p / "__init__.py").is_file())}
    assert entries == set(registry.BUILTIN_PLANTS)


def test_flatdesign_plants_is_the_registry_s_face():
    from flatdesign import plants
    assert (plants.get, plants.names, plants.register, plants.unregister) == (
        registry.get, registry.names, registry.register, registry.unregister)
    assert plants.BUILTIN_PLANTS == registry.BUILTIN_PLANTS
