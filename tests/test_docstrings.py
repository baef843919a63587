"""Every public entry point that README's "Python API" table names has a numpydoc docstring.

The table's first column holds fully qualified names in backticks, one row each: functions,
classes and methods (``module.Class.method``). For each one:

* the name resolves (a renamed or moved function makes its row fail), and a module-level name
  is exported by its module's ``__all__`` when the module has one;
* the docstring has a summary line, and only known numpydoc section headers (``Name`` over a
  line of dashes), each once and in numpydoc's order;
* ``Parameters`` names every parameter of the signature (``self``/``cls`` excepted, ``*args``
  and ``**kwargs`` with their stars or without), each as ``name : type``, and nothing that is not
  in the signature; a class may document its constructor in its own docstring or in
  ``__init__``'s;
* a function that can return a value has a ``Returns`` section (``Yields`` for a generator);
  whether it can is read from its source (a ``return`` with a value outside nested functions,
  or a return annotation other than ``None``). Classes need ``Parameters`` only.

The sections are parsed here in a few lines: numpydoc's own parser would pull Sphinx and a
dozen packages into the dev environment for the same header split.
"""

import ast
import importlib
import inspect
import pathlib
import re
import textwrap

import pytest

README = pathlib.Path(__file__).resolve().parents[1] / "README.md"
SECTION_TITLE = "## Python API"
# Fewer rows than this means the table was not found or not parsed, not that the API shrank.
MIN_ENTRIES = 20

# numpydoc's section names, in the order its format guide prescribes
# (https://numpydoc.readthedocs.io/en/latest/format.html).
SECTIONS = ("Parameters", "Attributes", "Methods", "Returns", "Yields", "Receives", "Other Parameters",
            "Raises", "Warns", "Warnings", "See Also", "Notes", "References", "Examples")
ROW_NAME = re.compile(r"^\|\s*`(flatdesign(?:\.\w+)+)`\s*\|")
ENTRY = re.compile(r"^(?P<names>\*{0,2}\w+(?:\s*,\s*\*{0,2}\w+)*)\s*(?::\s*(?P<type>\S.*))?$")


def readme_api_names(text: str) -> list[str]:
    """The qualified names in the first column of the table rows of README's API section."""
    lines = text.splitlines()
    try:
        start = lines.index(SECTION_TITLE)
    except ValueError:
        return []
    names = []
    for line in lines[start + 1:]:
        if line.startswith("## "):
            break
        match = ROW_NAME.match(line)
        if match:
            names.append(match.group(1))
    return names


API_NAMES = readme_api_names(README.read_text(encoding="utf-8"))


def resolve(qualname: str):
    """``(module, object, owner)`` for ``package.module.attr[.attr]``: the longest importable prefix."""
    parts = qualname.split(".")
    for i in range(len(parts), 0, -1):
        try:
            module = importlib.import_module(".".join(parts[:i]))
        except ModuleNotFoundError as exc:
            if exc.name is None or not ".".join(parts[:i]).startswith(exc.name):
                raise  # a missing dependency inside the module, not a missing module
            continue
        obj, owner = module, None
        for attr in parts[i:]:
            owner, obj = obj, getattr(obj, attr)
        return module, obj, owner
    raise ImportError(qualname)


def sections(doc: str) -> dict[str, list[str]]:
    """``{header: body lines}`` of a cleaned docstring; ``""`` holds the text before the first header."""
    lines = doc.splitlines()
    out, current = {"": []}, ""
    i = 0
    while i < len(lines):
        line = lines[i]
        underline = lines[i + 1] if i + 1 < len(lines) else ""
        if line.strip() and re.fullmatch(r"-{3,}", underline.strip()) and line == line.lstrip():
            current = line.strip()
            if current in out:
                raise ValueError(f"section {current!r} appears twice")
            out[current] = []
            i += 2
            continue
        out[current].append(line)
        i += 1
    return out


def documented_parameters(body: list[str]) -> dict[str, str | None]:
    """``{name: type}`` of a Parameters section: its unindented lines ``a, b : type``."""
    found = {}
    for line in body:
        if not line.strip() or line[0].isspace():
            continue
        match = ENTRY.match(line.strip())
        if not match:
            raise ValueError(f"Parameters entry {line!r} is not 'name : type'")
        for name in re.split(r"\s*,\s*", match.group("names")):
            found[name.lstrip("*")] = match.group("type")
    return found


def signature_parameters(obj) -> list[str]:
    sig = inspect.signature(obj)
    return [p.name for p in sig.parameters.values() if p.name not in ("self", "cls")]


def can_return_value(func) -> tuple[bool, bool]:
    """``(returns a value, is a generator)`` from the function's source and annotation."""
    func = inspect.unwrap(func)
    tree = ast.parse(textwrap.dedent(inspect.getsource(func)))
    node = tree.body[0]
    returns, yields = False, False
    stack = list(node.body)
    while stack:
        n = stack.pop()
        if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda, ast.ClassDef)):
            continue  # a nested function's return is not ours
        if isinstance(n, ast.Return) and n.value is not None and not (
                isinstance(n.value, ast.Constant) and n.value.value is None):
            returns = True
        if isinstance(n, (ast.Yield, ast.YieldFrom)):
            yields = True
        stack.extend(ast.iter_child_nodes(n))
    annotation = inspect.signature(func).return_annotation
    if annotation not in (inspect.Signature.empty, None, "None"):
        returns = True
    return returns, yields


def docstring_problems(obj) -> list[str]:
    """What ``obj``'s docstring lacks (empty if nothing)."""
    problems = []
    is_class = inspect.isclass(obj)
    doc = inspect.getdoc(obj)
    if is_class and "__init__" in vars(obj) and vars(obj)["__init__"].__doc__:
        doc = (obj.__doc__ and inspect.cleandoc(obj.__doc__) or "") + "\n\n" + inspect.cleandoc(
            vars(obj)["__init__"].__doc__)
    if not doc or not doc.strip():
        return problems + ["no docstring"]
    try:
        parts = sections(doc)
    except ValueError as exc:
        return problems + [str(exc)]
    head = [line for line in parts[""] if line.strip()]
    if not head:
        problems.append("no summary line")
    unknown = [name for name in parts if name and name not in SECTIONS]
    if unknown:
        problems.append(f"unknown section(s) {unknown} (numpydoc knows {', '.join(SECTIONS)})")
    known = [name for name in parts if name in SECTIONS]
    if known != sorted(known, key=SECTIONS.index):
        problems.append(f"sections {known} are not in numpydoc's order {[n for n in SECTIONS if n in known]}")

    params = signature_parameters(obj)
    if params:
        if "Parameters" not in parts:
            problems.append(f"no Parameters section (signature: {', '.join(params)})")
        else:
            try:
                documented = documented_parameters(parts["Parameters"])
            except ValueError as exc:
                problems.append(str(exc))
            else:
                missing = [p for p in params if p not in documented]
                extra = [p for p in documented if p not in params]
                untyped = [p for p, t in documented.items() if p in params and not t]
                if missing:
                    problems.append(f"Parameters does not document {missing}")
                if extra:
                    problems.append(f"Parameters documents {extra}, which the signature does not have")
                if untyped:
                    problems.append(f"Parameters gives no type for {untyped} (write 'name : type')")
    if not is_class:
        returns, yields = can_return_value(obj)
        wanted = "Yields" if yields else "Returns" if returns else None
        if wanted and not any(line.strip() for line in parts.get(wanted, [])):
            problems.append(f"no {wanted} section, yet it " + ("yields" if yields else "returns a value"))
    return problems


def test_readme_names_the_api():
    assert len(API_NAMES) >= MIN_ENTRIES, (
        f"README's {SECTION_TITLE!r} table lists {len(API_NAMES)} names; expected a row per entry point")
    duplicates = sorted({n for n in API_NAMES if API_NAMES.count(n) > 1})
    assert not duplicates, f"README lists {duplicates} twice"
    private = [n for n in API_NAMES if any(part.startswith("_") for part in n.split("."))]
    assert not private, f"README lists private names {private}"


@pytest.mark.parametrize("qualname", API_NAMES)
def test_readme_name_resolves(qualname):
    try:
        module, obj, owner = resolve(qualname)
    except (ImportError, AttributeError) as exc:
        pytest.fail(f"README names {qualname}, which does not resolve: {exc}")
    exported = getattr(module, "__all__", None)
    if owner is module and exported is not None:
        assert qualname.rsplit(".", 1)[1] in exported, f"{qualname} is not in {module.__name__}.__all__"
    assert inspect.isclass(obj) or inspect.isroutine(obj), f"{qualname} is a {type(obj).__name__}"


@pytest.mark.parametrize("qualname", API_NAMES)
def test_numpydoc_docstring(qualname):
    try:
        obj = resolve(qualname)[1]
    except (ImportError, AttributeError):
        pytest.skip("does not resolve (test_readme_name_resolves fails)")
    problems = docstring_problems(obj)
    assert not problems, f"{qualname}:\n  " + "\n  ".join(problems)


# The checker itself, on docstrings that must pass and fail.

def _good(a, b, *args, c=1, **kwargs):
    """Summary.

    Parameters
    ----------
    a, b : float
        Two numbers.
    *args : float
    c : int
    **kwargs : dict

    Returns
    -------
    float
    """
    return a


def _no_returns(a):
    """Summary.

    Parameters
    ----------
    a : float
    """
    return a


def _stale(a):
    """Summary.

    Parameters
    ----------
    a : float
    b : float
    """


def _untyped(a):
    """Summary.

    Parameters
    ----------
    a
        Something.
    """


def _generator(n):
    """Summary.

    Parameters
    ----------
    n : int

    Returns
    -------
    int
    """
    yield n


def _nested_return(n):
    """Summary.

    Parameters
    ----------
    n : int
    """
    def inner():
        return n
    inner()


def _misordered(a):
    """Summary.

    Returns
    -------
    float

    Parameters
    ----------
    a : float
    """
    return a


def _undocumented(a):
    return a


@pytest.mark.parametrize("func, expected", [
    (_good, None),
    (_no_returns, "no Returns section"),
    (_misordered, "not in numpydoc's order"),
    (_undocumented, "no docstring"),
    (_stale, "which the signature does not have"),
    (_untyped, "gives no type"),
    (_generator, "no Yields section"),
    (_nested_return, None),
], ids=lambda v: getattr(v, "__name__", v))
def test_checker(func, expected):
    problems = docstring_problems(func)
    if expected is None:
        assert problems == []
    else:
        assert any(expected in p for p in problems), problems


def test_readme_parser_reads_the_first_column_of_the_section_only():
    text = "\n".join([
        "## Python API", "Prose naming `flatdesign.errors.ParameterError` is not an entry.",
        "| entry point | what it does |", "|---|---|", "| **Stage** | |",
        "| `flatdesign.plants.get` | a plant by name |", "### A subsection",
        "| `flatdesign.plants.names` | the names; see `flatdesign.plants.get` |",
        "## Architecture", "| `flatdesign.plants.register` | not in the section |"])
    assert readme_api_names(text) == ["flatdesign.plants.get", "flatdesign.plants.names"]
    assert readme_api_names("## Other\n| `flatdesign.plants.get` | |") == []
