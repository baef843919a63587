"""Export a design's sampled controller to dependency-free C99, for any plant.

The control law is never written by hand: CasADi's code generator runs on
:func:`flatdesign.control.controller.controller_step_function` with the design's
constants baked in, and on the design's reference (``Reference.casadi_jet``); a
small wrapper from ``flatdesign/export/templates`` adds the state struct, the
NaN/Inf checks and the return codes (:mod:`flatdesign.export.c_api`). The export
directory holds::

    flatdesign_controller.h   public API: generic (fd_init_state, fd_step_plant, ...),
                              plus the plant's own, if it has one (PlantExtras.c_api)
    flatdesign_controller.c   wrapper: state, input checks, return codes
    fd_controller_gen.c/.h    CasADi-generated step and reference (internal)
    Makefile                  builds libflatdesign_controller.a
    example/                  the design's own scenario in closed loop (main.c, and
                              fd_example_plant.c, the simulator's RK4 of the plant)
    pil/                      processor in the loop on an emulated Cortex-M4F
                              (make pil; flatdesign.export.pil)
    flatdesign_export.json    manifest: what was exported from what, and the SHA-256
                              of every file (written last)

**Certified or refused.** Before anything is written the design is certified
(:mod:`flatdesign.export.record`): both criteria, the sampled error dynamics and a
simulation of its own scenario. A design that fails any of them is refused with
:class:`~flatdesign.errors.ExportError` unless ``allow_uncertified`` (CLI
``--allow-uncertified``); the header then says so in its first lines. A reference
the actuators cannot follow (:mod:`flatdesign.simulation.feasibility`) is refused
unless ``allow_infeasible`` (``--allow-infeasible``), and the header says that too.

**Re-export never destroys work** (:mod:`flatdesign.export.out_dir`): an edited
file stops the export unless ``force``; files the export did not write are never
touched; symbolic links are not followed; the manifest is written last; a lock
keeps concurrent exports apart.

``use_float=True`` (``--float``) makes the generated code single precision
throughout (:mod:`flatdesign.export.codegen`), clean under
``-Wdouble-promotion -Wfloat-conversion``; the example's plant stays double.

Examples
--------
>>> import tempfile, pathlib
>>> from flatdesign.export.c_export import export_c
>>> paths = export_c("default", pathlib.Path(tempfile.mkdtemp()) / "ctrl")
>>> paths[0].name, paths[-1].name
('flatdesign_controller.h', 'flatdesign_export.json')
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from importlib import resources
from pathlib import Path

import casadi as ca

from flatdesign import __version__
from flatdesign.errors import ExportError, describe
from flatdesign.export import c_text
from flatdesign.export.c_api import GENERATED_FUNCTION, ApiDimensions, check_reference_size, export_sources
from flatdesign.export.codegen import generate_c_text
from flatdesign.export.out_dir import JOURNAL, MANIFEST, write_export
from flatdesign.export.record import design_identity, export_record
from flatdesign.simulation.design import Design, read_design
from flatdesign.simulation.feasibility import require_feasible

__all__ = ["MANIFEST", "JOURNAL", "GENERATED_FUNCTION", "export_c", "generate_c", "resolve_design",
           "copy_runtime_template"]


def resolve_design(design_or_name):
    """``(Design, DesignIdentity)`` of a :class:`Design`, a built-in design name or a TOML path.

    A file is read once (:func:`~flatdesign.simulation.design.read_design`):
    its hash is of the very bytes that were parsed, so it describes what was
    exported even if the file changes meanwhile.
    """
    if isinstance(design_or_name, Design):
        return design_or_name, design_identity(design_or_name)
    if isinstance(design_or_name, (str, Path)):
        loaded = read_design(design_or_name)
        return loaded.design, design_identity(loaded.source)
    raise ExportError(f"design: expected a Design, a built-in design name or a TOML path, "
                      f"got {describe(design_or_name)}")


def generate_c(functions, basename: str, directory, use_float: bool = False, prefix: str | None = None):
    """Write ``basename.c`` and ``basename.h`` generated from CasADi ``functions`` into ``directory``.

    Parameters
    ----------
    functions : sequence of casadi.Function
        Functions to generate; their names become the C symbols.
    basename : str
        File stem (a C identifier).
    directory : path-like
        Existing directory receiving the two files (each written atomically).
    use_float : bool
        Single-precision code (:mod:`flatdesign.export.codegen`).
    prefix : str, optional
        Prefix of CasADi's internal symbols (default ``basename + "_"``).

    Returns
    -------
    tuple of Path
        ``(c_file, h_file)``.

    Raises
    ------
    ExportError
        If a file cannot be written.

    Examples
    --------
    >>> import tempfile
    >>> x = ca.SX.sym("x")
    >>> c, h = generate_c([ca.Function("fdex_sq", [x], [x * x])], "fdex_gen", tempfile.mkdtemp())
    >>> "fdex_sq" in h.read_text()
    True
    """
    c_text_, h_text = generate_c_text(functions, c_text.identifier(basename, "basename"), use_float, prefix)
    directory = Path(directory)
    paths = []
    for path, text in ((directory / f"{basename}.c", c_text_), (directory / f"{basename}.h", h_text)):
        try:
            fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=directory)
        except OSError as exc:
            raise ExportError(f"directory: cannot write {path}: {exc.strerror or type(exc).__name__}") from exc
        try:
            with os.fdopen(fd, "w") as fh:
                fh.write(text)
            os.replace(tmp, path)
        except OSError as exc:
            os.unlink(tmp)
            raise ExportError(f"directory: cannot write {path}: {exc.strerror or type(exc).__name__}") from exc
        paths.append(path)
    return tuple(paths)


def _manifest_text(record, design_name: str, use_float: bool, dims: ApiDimensions, files: dict,
                   allow_uncertified: bool, allow_infeasible: bool, allow_unproved: bool) -> str:
    manifest = {"generator": "flatdesign", "version": __version__, "casadi": ca.__version__,
                "complete": True, "design_name": str(design_name), "float": use_float,
                "precision": "float" if use_float else "double", "certified": record.certified,
                "allow_uncertified": allow_uncertified, "allow_unproved": allow_unproved,
                "allow_infeasible": allow_infeasible, **record.to_dict(), "api": dims.as_dict(),
                "files": dict(sorted(files.items()))}
    return json.dumps(manifest, indent=2, allow_nan=False) + "\n"


def export_c(design, out_dir, use_float: bool = False, design_name: str | None = None, *,
             allow_uncertified: bool = False, allow_infeasible: bool = False, allow_unproved: bool = False,
             force: bool = False):
    """Write the C controller of ``design`` into ``out_dir``.

    Parameters
    ----------
    design : Design, str or Path
        A design, a built-in design name or a TOML path.
    out_dir : path-like
        Target directory: new, empty, or a previous export (see
        :mod:`flatdesign.export.out_dir` for what may be overwritten).
    use_float : bool
        ``fd_real = float`` (literals and math calls too), for FPUs without double.
    design_name : str, optional
        Name recorded in the header comment and manifest (default: the design's).
    allow_uncertified : bool
        Export a design that fails a criterion, whose sampled error dynamics are
        unstable or whose own scenario does not settle; the header says so.
    allow_unproved : bool
        Export a design whose plant's proofs (:func:`flatdesign.symbolic.proofs.verify`) do not all
        hold: refuted or not proved; the header names each one and its identity.
    allow_infeasible : bool
        Export a design whose reference needs more than an actuator's limit, or whose motion
        spans too few samples (:func:`flatdesign.simulation.feasibility.require_feasible`); the
        header says so.
    force : bool
        Overwrite files of a previous export that were edited since.

    Returns
    -------
    list of Path
        The files of the export, header first, manifest last.

    Raises
    ------
    ExportError
        An uncertified design (without ``allow_uncertified``), a plant whose proofs do not all hold
        (without ``allow_unproved``), a reference that
        cannot be written in C or whose C would be too large
        (:data:`~flatdesign.export.c_api.MAX_REFERENCE_OPERATIONS`), or an ``out_dir`` that cannot be used: one line
        naming the reason. Nothing is written then.
    flatdesign.errors.ParameterError
        An infeasible reference (without ``allow_infeasible``).
    """
    for name, value in (("use_float", use_float), ("allow_uncertified", allow_uncertified),
                        ("allow_infeasible", allow_infeasible), ("allow_unproved", allow_unproved), ("force", force)):
        if not isinstance(value, bool):
            raise ExportError(f"{name}: expected True or False, got {describe(value)}")
    if isinstance(out_dir, str) and not out_dir.strip():
        raise ExportError(f"out_dir (--out): expected a directory path, got {out_dir!r}")
    design, identity = resolve_design(design)
    design_name = design.name if design_name is None else str(design_name)
    check_reference_size(design)  # before the certificate: a reference too large for C is refused at once
    feasibility = require_feasible(design, allow=allow_infeasible)
    record = export_record(design, identity, feasibility)
    refusals = record.loop_refusals()
    if refusals and not allow_uncertified:
        raise ExportError(f"design {design.name!r} is not certified: {'; '.join(refusals)} "
                          "(export it anyway with --allow-uncertified)")
    unproved = record.proof_refusals()
    if unproved and not allow_unproved:
        raise ExportError(f"design {design.name!r}: {'; '.join(unproved)} "
                          "(export it anyway with --allow-unproved)")
    sources = export_sources(design, record, use_float, design_name)
    dims = ApiDimensions.of(design.controller_config())
    contents = {rel: text.encode("utf-8") for rel, text in sources.items()}
    return write_export(out_dir, contents,
                        lambda files: _manifest_text(record, design_name, use_float, dims, files,
                                                     allow_uncertified, allow_infeasible, allow_unproved),
                        force=force)


def copy_runtime_template(name: str, target) -> Path:
    """Copy a file from ``export/templates`` (used by :mod:`flatdesign.export.c_runtime`)."""
    target = Path(target)
    with resources.as_file(resources.files("flatdesign").joinpath("export", "templates", name)) as src:
        shutil.copyfile(src, target)
    return target

