"""Export the sampled controller to dependency-free C99 (issue 5).

The control law is never written by hand: :func:`generate_c` runs CasADi's
code generator on :func:`flatdesign.control.controller.controller_step_function`
with the design's constants baked in, and a small wrapper from
``flatdesign/export/templates`` adds the state struct, the NaN/Inf checks (an overflow
inside the step, the generated ``valid`` output, is bad input too) and the
return codes. The export directory holds::

    flatdesign_controller.h   public API (fd_init, fd_step, FD_* constants)
    flatdesign_controller.c   wrapper: state, input checks, return codes
    fd_controller_gen.c/.h    CasADi-generated step (internal)
    Makefile                  builds libflatdesign_controller.a
    example/main.c, Makefile  closed-loop circle-tracking demo
    pil/                      processor in the loop on an emulated Cortex-M4F
                              (make pil; flatdesign.export.pil)
    flatdesign_export.json    manifest: marks the directory as an export

``--float`` (``use_float=True``) makes the generated code single precision
throughout: CasADi's ``casadi_real`` option sets the type, and a checked
post-processing pass adds the ``f`` suffix to floating literals and maps the
libm calls to their ``float`` variants (``sin`` -> ``sinf``), so the code is
clean under ``-Wdouble-promotion -Wfloat-conversion``.

Examples
--------
>>> import tempfile, pathlib
>>> from flatdesign.export.c_export import export_c
>>> paths = export_c("default", pathlib.Path(tempfile.mkdtemp()) / "ctrl")  # doctest: +SKIP
"""

from __future__ import annotations

import json
import os
import re
import shutil
import tempfile
from importlib import resources
from pathlib import Path
from string import Template

import casadi as ca

from flatdesign import __version__
from flatdesign.control.controller import ControllerConfig, controller_step_function
from flatdesign.errors import ExportError

__all__ = ["MANIFEST", "GENERATED_FUNCTION", "export_c", "generate_c", "resolve_config"]

MANIFEST = "flatdesign_export.json"
GENERATED_BASENAME = "fd_controller_gen"
GENERATED_FUNCTION = "fdgen_step"

# libm functions CasADi may emit, mapped to their C99 float variants.
_MATH_FUNCTIONS = ("sin", "cos", "tan", "asin", "acos", "atan", "atan2", "sinh", "cosh", "tanh",
                   "asinh", "acosh", "atanh", "exp", "expm1", "log", "log1p", "log10", "pow",
                   "sqrt", "cbrt", "fabs", "fmax", "fmin", "floor", "ceil", "fmod", "copysign",
                   "erf", "erfc", "hypot", "remainder", "round", "trunc")
_MATH_CALL = re.compile(r"(?<![\w.])(" + "|".join(_MATH_FUNCTIONS) + r")\s*\(")
# A floating literal as CasADi prints it (``20.``, ``8.0000000000000002e-02``,
# ``1e-05``); integers such as array indices are left alone.
_FLOAT_LITERAL = re.compile(
    r"(?<![\w.])((?:\d+\.\d*|\.\d+)(?:[eE][+-]?\d+)?|\d+[eE][+-]?\d+)(?![\w.])")
# CasADi writes if_else and logical not on reals as ``(a06?x:0)`` and
# ``(!a06)``; clang's -Wfloat-conversion flags the implicit real -> bool, so
# they are rewritten as the equivalent explicit comparisons (NaN behaves the
# same: NaN != 0 is true, NaN == 0 is false).
_REAL_VAR = r"(a\d+|w\[\d+\])"
_REAL_AS_CONDITION = re.compile(r"\(" + _REAL_VAR + r"\?")
_REAL_NOT = re.compile(r"\(!" + _REAL_VAR + r"\)")
_HELPER_DEF = re.compile(r"^(casadi_real casadi_\w+\()", re.M)
_GUARDED_READ = re.compile(r"arg\[(\d+)\]\s*\?\s*arg\[\1\]\[(\d+)\]\s*:\s*0")
_FUNC_DEF = re.compile(r"^(?P<head>[A-Za-z_][^\n;#=]*?\b\w+\((?P<params>[^()]*)\)\s*\{)", re.M)


def resolve_config(design_or_config) -> ControllerConfig:
    """Return the :class:`ControllerConfig` of a config, a Design, or a design name/path."""
    if isinstance(design_or_config, ControllerConfig):
        return design_or_config
    if hasattr(design_or_config, "controller_config"):
        return design_or_config.controller_config()
    if isinstance(design_or_config, (str, Path)):
        from flatdesign.simulation.design import load_design  # lazy: design imports the simulator stack

        return load_design(design_or_config).controller_config()
    raise ExportError("design: expected a Design, a ControllerConfig or a design name/path, "
                      f"got {type(design_or_config).__name__}")


def _c_literal(value: float, use_float: bool) -> str:
    """A C literal of ``value`` that round-trips (``repr`` is shortest exact)."""
    text = repr(float(value))
    if "." not in text and "e" not in text:
        text += ".0"
    return text + ("f" if use_float else "")


def _floatify(text: str) -> str:
    """Make generated C single precision: ``f`` literals and ``sinf``-style calls."""
    out = []
    # Literals inside comments and strings are left as they are.
    for chunk in re.split(r"(/\*.*?\*/|\"(?:\\.|[^\"\\])*\")", text, flags=re.S):
        if chunk.startswith("/*") or chunk.startswith('"'):
            out.append(chunk)
            continue
        chunk = _FLOAT_LITERAL.sub(lambda m: m.group(1) + "f", chunk)
        chunk = _MATH_CALL.sub(lambda m: m.group(1) + "f(", chunk)
        out.append(chunk)
    return "".join(out)


def _silence_unused_parameters(text: str) -> str:
    """Add ``(void)param;`` to every generated function body.

    CasADi's calling convention passes ``iw, w, mem`` to every function, used
    or not, which ``-Wextra`` reports; a cast to void is the portable fix
    (pragmas are compiler specific). It is harmless when a parameter is used.
    """
    def add_casts(match):
        names = []
        for param in match.group("params").split(","):
            param = param.strip()
            if param and param != "void":
                names.append(re.findall(r"\w+", param)[-1])
        if not names:
            return match.group(0)
        return match.group(0) + " " + " ".join(f"(void){n};" for n in names)

    return _FUNC_DEF.sub(add_casts, text)


def _write_file(path: Path, text: str, what: str = "out_dir (--out)") -> None:
    """Write ``text`` to ``path`` atomically (temporary file + rename).

    A failed write leaves either the old file or none, never a truncated one;
    ``OSError`` becomes a one-line :class:`ExportError` naming the path.
    """
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_text(text)
        os.replace(tmp, path)
    except OSError as exc:
        try:
            tmp.unlink()
        except OSError:
            pass
        reason = exc.strerror or type(exc).__name__
        raise ExportError(f"{what}: cannot write {path}: {reason}") from exc


def _generate_c_text(functions, basename: str, use_float: bool = False,
                     prefix: str | None = None) -> tuple[str, str]:
    """Text of ``basename.c`` and ``basename.h`` (see :func:`generate_c`)."""
    opts = {"with_header": True, "casadi_real": "float" if use_float else "double",
            "casadi_int": "int", "main": False, "mex": False, "with_mem": False,
            "prefix": prefix or f"{basename}_"}
    cg = ca.CodeGenerator(basename, opts)
    for f in functions:
        cg.add(f)
    # CodeGenerator.generate writes into the working directory unless given a
    # prefix path; a temporary directory keeps partial output out of DIR.
    with tempfile.TemporaryDirectory() as tmp:
        cg.generate(str(Path(tmp)) + "/")
        c_text = (Path(tmp) / f"{basename}.c").read_text()
        h_text = (Path(tmp) / f"{basename}.h").read_text()
    c_text = _silence_unused_parameters(c_text)
    # CasADi's scalar helpers (casadi_fmax, ...) have external linkage, which
    # stops the compiler from inlining them into the step; internal linkage
    # lets it, and keeps them out of the library's symbol table.
    c_text = _HELPER_DEF.sub(r"static \1", c_text)
    # ``arg[i]? arg[i][j] : 0`` lets CasADi callers omit inputs; the wrapper
    # always passes every input, and the branch per read blocks sin/cos
    # fusion and makes the compiler duplicate the step, so reads are direct.
    # Contract of the generated functions: every arg[i] is non-NULL.
    c_text = _GUARDED_READ.sub(r"arg[\1][\2]", c_text)
    c_text = _REAL_AS_CONDITION.sub(r"(\1!=0?", c_text)
    c_text = _REAL_NOT.sub(r"(\1==0)", c_text)
    if use_float:
        c_text, h_text = _floatify(c_text), _floatify(h_text)
        if re.search(r"\b(double)\b", c_text.split("*/", 1)[-1]):
            raise ExportError("float export: generated code still mentions double")
    return c_text, h_text


def generate_c(functions, basename: str, directory, use_float: bool = False,
               prefix: str | None = None):
    """Generate ``basename.c`` and ``basename.h`` from CasADi functions.

    Parameters
    ----------
    functions : sequence of casadi.Function
        Functions to generate; their names become the C symbols.
    basename : str
        File stem (a C identifier).
    directory : path-like
        Existing directory receiving the two files.
    use_float : bool
        Single-precision code (``casadi_real = float`` plus float literals/calls).
    prefix : str, optional
        Prefix of CasADi's internal helper symbols (default ``basename + "_"``),
        so several generated files can be linked together.

    Returns
    -------
    tuple of Path
        ``(c_file, h_file)``.

    Raises
    ------
    ExportError
        If a file cannot be written (each file is written atomically).
    """
    directory = Path(directory)
    c_text, h_text = _generate_c_text(functions, basename, use_float, prefix)
    c_path, h_path = directory / f"{basename}.c", directory / f"{basename}.h"
    _write_file(c_path, c_text, "directory")
    _write_file(h_path, h_text, "directory")
    return c_path, h_path


def _template(name: str) -> Template:
    return Template(resources.files("flatdesign").joinpath("export", "templates", *name.split("/")).read_text())


def _substitutions(config: ControllerConfig, use_float: bool, design_name: str) -> dict:
    n = config.outer_order
    xi_member = (f"    fd_real xi[2][{n}]; /* outer-loop state per axis: xi[0] x, xi[1] y */\n"
                 if n else "")
    lit = lambda v: _c_literal(v, use_float)  # noqa: E731 - local shorthand
    values = dict(zip(config.model.parameter_keys, config.params))
    (u_max,) = config.carried_bounds.values()
    return {
        "version": __version__, "design_name": design_name.replace("*/", "* /"),
        "real_name": "float" if use_float else "double", "is_float": int(use_float),
        "real_literal": "(x##f)" if use_float else "(x)",
        "sample_time": lit(config.sample_time), "wheel_radius": lit(values["wheel_radius"]),
        "track_width": lit(values["track_width"]), "wheel_speed_max": lit(values["wheel_speed_max"]),
        "u_min": lit(config.guard_floor), "direction": str(int(config.direction)), "u_max": lit(u_max),
        "outer_order": str(n), "state_size": str(config.state_size), "xi_member": xi_member,
        "age_never": lit(1e12), "age_index": str(config.state_layout["age"].start),
        "y_index": str(config.state_layout["y_last"].start),
    }


_OUT = "out_dir (--out)"
# Written by the example/library Makefiles, removed on re-export.
_BUILD_PRODUCTS = ("example/fd_example", "libflatdesign_controller.a")


def _read_manifest(out_dir: Path):
    """The ``files`` list of a previous flatdesign export in ``out_dir``, else None."""
    try:
        previous = json.loads((out_dir / MANIFEST).read_text())
        files = previous["files"] if previous.get("generator") == "flatdesign" else None
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        files = None
    return files if isinstance(files, list) else None


def _prepare_out_dir(out_dir: Path, targets) -> None:
    """Make ``out_dir`` ready for ``targets`` (relative paths); refuse to clobber anything else.

    Every check runs before anything is removed, so a refused export leaves a
    previous export exactly as it was.
    """
    if out_dir.exists() and not out_dir.is_dir():
        raise ExportError(f"{_OUT}: {out_dir} exists and is not a directory")
    if out_dir.exists():
        try:
            # Empty sub-directories (an export that failed before its first
            # file) hold nothing to clobber.
            empty = not any(not q.is_dir() for q in out_dir.rglob("*"))
        except OSError as exc:
            raise ExportError(f"{_OUT}: cannot read {out_dir}: {exc.strerror}") from exc
        files = [] if empty else _read_manifest(out_dir)
        if files is None:
            raise ExportError(f"{_OUT}: {out_dir} is not empty and is not a previous flatdesign "
                              "export; refusing to overwrite it (choose an empty or new directory)")
    else:
        files = []
    for rel in targets:
        path = out_dir / rel
        for parent in reversed(path.relative_to(out_dir).parents):
            folder = out_dir / parent
            if folder != out_dir and folder.exists() and not folder.is_dir():
                raise ExportError(f"{_OUT}: {folder} exists and is not a directory; remove it "
                                  "or choose another directory")
        if path.exists() and not path.is_file():
            raise ExportError(f"{_OUT}: {path} exists and is not a regular file; remove it "
                              "or choose another directory")
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        # Remove only what the previous export wrote (and its build products or
        # temporary files of an interrupted export), and only inside out_dir.
        root = out_dir.resolve()
        stale = [out_dir / str(rel) for rel in [*files, *_BUILD_PRODUCTS]]
        stale += [*out_dir.glob("*.o"), *out_dir.glob(".*.tmp"), *out_dir.glob("example/.*.tmp")]
        for target in stale:
            target = target.resolve()
            if root in target.parents and target.is_file():
                target.unlink()
        for rel in targets:
            (out_dir / rel).parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        where = f" {exc.filename}" if exc.filename else f" {out_dir}"
        raise ExportError(f"{_OUT}: cannot prepare{where}: {exc.strerror or type(exc).__name__}") from exc


def _manifest_text(design_name: str, use_float: bool, files, complete: bool) -> str:
    manifest = {"generator": "flatdesign", "version": __version__, "design": str(design_name),
                "float": use_float, "casadi": ca.__version__, "complete": complete, "files": files}
    return json.dumps(manifest, indent=2) + "\n"


def export_c(design_or_config, out_dir, use_float: bool = False, design_name: str | None = None):
    """Write the C controller for a design into ``out_dir``.

    Parameters
    ----------
    design_or_config : Design, ControllerConfig, str or Path
        What to export; a string is a built-in design name or a TOML path.
    out_dir : path-like
        Target directory. Created if missing; an existing non-empty directory
        must be a previous flatdesign export (it has ``flatdesign_export.json``).
    use_float : bool
        ``fd_real = float`` (literals and math calls too), for FPUs without double.
    design_name : str, optional
        Name recorded in the header comment and manifest.

    Returns
    -------
    list of Path
        Files written, header first.

    Raises
    ------
    ExportError
        If ``out_dir`` cannot be used or a file cannot be written. All code is
        generated before ``out_dir`` is touched; the manifest is written first
        (``"complete": false``) and rewritten last (``true``), and every file is
        written atomically, so an export that fails half-way is still
        recognized, and cleaned up, by the next export into the same directory.
    """
    if not isinstance(use_float, bool):
        raise ExportError(f"use_float: expected True or False, got {use_float!r}")
    config = resolve_config(design_or_config)
    if design_name is None:
        design_name = (str(design_or_config) if isinstance(design_or_config, (str, Path))
                       else getattr(design_or_config, "name", "custom"))
    out_dir = Path(out_dir)

    # The wrapper applies the bad-input rule itself (valid < 0.5: FD_BAD_INPUT, nothing
    # written), so the generated step skips the selections it would never read.
    step = controller_step_function(config, select_invalid=False)
    # Renamed so the generated symbols (fdgen_step, fdgen_step_work, ...) stay
    # out of the public fd_ namespace. ca.cse merges the repeated sin/cos of
    # the heading (outer loop and rho each build their own): same operations
    # on the same operands, so the results are unchanged, only computed once.
    sx_in = step.sx_in()
    named = ca.Function(GENERATED_FUNCTION, sx_in, ca.cse(step(*sx_in)), step.name_in(),
                        step.name_out())
    gen_c, gen_h = _generate_c_text([named], GENERATED_BASENAME, use_float, prefix="fdgen_")

    subs = _substitutions(config, use_float, str(design_name))
    contents = {}
    for template, target in (("flatdesign_controller.h", "flatdesign_controller.h"),
                             ("flatdesign_controller.c", "flatdesign_controller.c"),
                             (None, f"{GENERATED_BASENAME}.c"), (None, f"{GENERATED_BASENAME}.h"),
                             ("Makefile", "Makefile"),
                             ("example_main.c", "example/main.c"),
                             ("example_Makefile", "example/Makefile"),
                             # processor in the loop (flatdesign.export.pil)
                             ("pil/Makefile", "pil/Makefile"), ("pil/startup.S", "pil/startup.S"),
                             ("pil/mps2_an386.ld", "pil/mps2_an386.ld"),
                             ("pil/footprint.c", "pil/footprint.c"),
                             ("pil/stack_probe.c", "pil/stack_probe.c")):
        if template is None:
            contents[target] = gen_c if target.endswith(".c") else gen_h
        else:
            contents[target] = _template(template).substitute(subs)
    files = list(contents)

    _prepare_out_dir(out_dir, [*files, MANIFEST])
    _write_file(out_dir / MANIFEST, _manifest_text(design_name, use_float, files, False))
    written = []
    for rel, text in contents.items():
        _write_file(out_dir / rel, text)
        written.append(out_dir / rel)
    _write_file(out_dir / MANIFEST, _manifest_text(design_name, use_float, files, True))
    return written + [out_dir / MANIFEST]


def copy_runtime_template(name: str, target) -> Path:
    """Copy a file from ``export/templates`` (used by :mod:`flatdesign.export.c_runtime`)."""
    target = Path(target)
    with resources.as_file(resources.files("flatdesign").joinpath("export", "templates", name)) as src:
        shutil.copyfile(src, target)
    return target
