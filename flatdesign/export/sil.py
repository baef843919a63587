"""Software in the loop (SIL): build an export as a user would, and run it against the Python controller.

* :func:`build_export` -- build an export directory (``make`` with its own
  Makefile, or ``cc`` directly when ``make`` is missing) with the strict flags
  :data:`STRICT_CFLAGS` (any warning is an error), optionally build and run
  the closed-loop example; raises :class:`~flatdesign.errors.ExportError` on
  any failure, with the compiler's diagnostics.
* :func:`sil_comparison` -- simulate one design twice on the same plant, once
  with the Python/CasADi controller and once with the compiled C controller
  (:class:`flatdesign.export.c_runtime.CController`) in its place, and compare
  the plant states, the actuator commands and their differences (:class:`SilData`).

The figure is :func:`flatdesign.report.sil_figures.sil_plot`.

Examples
--------
>>> import dataclasses
>>> from flatdesign.simulation.design import load_design
>>> data = sil_comparison(dataclasses.replace(load_design("default"), duration=1.0))  # doctest: +SKIP
>>> bool(data.max_position_difference_m < 1e-9)  # doctest: +SKIP
True
"""

from __future__ import annotations

import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flatdesign.compile_cache import find_compiler
from flatdesign.errors import ExportError
from flatdesign.export.c_runtime import CController
from flatdesign.simulation.simulator import simulate

__all__ = ["STRICT_CFLAGS", "build_export", "SilData", "sil_comparison"]

#: Flags of the report's build: C99, all warnings, any warning fails the build.
STRICT_CFLAGS = ("-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic")


def _run(cmd, cwd):
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    log = f"$ {' '.join(map(str, cmd))}\n{proc.stdout}{proc.stderr}"
    if proc.returncode != 0:
        raise ExportError(f"C build failed (exit {proc.returncode}):\n{log.strip()[:4000]}")
    return log


def build_export(export_dir, cflags=STRICT_CFLAGS, cc: str | None = None, example: bool = True) -> str:
    """Build ``libflatdesign_controller.a`` (and the example, then run it) in ``export_dir``.

    Parameters
    ----------
    export_dir : path-like
        A directory written by :func:`flatdesign.export.c_export.export_c`.
    cflags : sequence of str
        Compiler flags (default :data:`STRICT_CFLAGS`: any warning fails the build).
    cc : str, optional
        Compiler; default :func:`flatdesign.compile_cache.find_compiler`.
    example : bool
        Also build the closed-loop example and run it.

    Returns
    -------
    str
        The build log (commands and their output).

    Raises
    ------
    flatdesign.errors.ExportError
        If a command fails or prints a warning (``-Werror``).
    """

    export_dir = Path(export_dir).resolve()  # commands run with cwd=export_dir
    compiler = find_compiler(cc)
    flags = " ".join(cflags)
    log = []
    make = shutil.which("make")
    if make:
        targets = ["all"] + (["example"] if example else [])
        log.append(_run([make, "-C", str(export_dir), f"CC={compiler}", f"CFLAGS={flags}", *targets], export_dir))
    else:  # the same compilation, without make
        objs = []
        for src in ("flatdesign_controller.c", "fd_controller_gen.c"):
            obj = src[:-2] + ".o"
            log.append(_run([compiler, *cflags, "-c", src, "-o", obj], export_dir))
            objs.append(obj)
        log.append(_run(["ar", "rcs", "libflatdesign_controller.a", *objs], export_dir))
        if example:
            log.append(_run([compiler, *cflags, "-I..", "main.c", "../libflatdesign_controller.a", "-lm",
                             "-o", "fd_example"], export_dir / "example"))
    for line in "".join(log).splitlines():
        if "warning:" in line:  # -Werror makes this unreachable, unless cflags were overridden
            raise ExportError(f"C build printed a warning: {line}")
    if example:
        log.append(_run(["./fd_example"], export_dir / "example"))
    return "".join(log)


@dataclass(frozen=True, eq=False)
class SilData:
    """Python and C runs of one design on the same plant, row ``k`` = time ``t[k]``.

    ``actuator_units`` (one per actuator, ``""`` where unknown) label the figure;
    :func:`flatdesign.report.sil_figures.sil_data` fills them in.
    """

    t: np.ndarray
    reference: np.ndarray          # (N, 2) the flat-output reference
    python_states: np.ndarray      # (N, n_x) plant states under the Python controller
    c_states: np.ndarray           # (N, n_x) under the C controller
    python_actuators: np.ndarray   # (N, n_act) actuator commands of the Python controller
    c_actuators: np.ndarray        # (N, n_act) of the C controller
    position_difference_m: np.ndarray  # (N,) |p_C - p_Py| over the first two states
    actuator_difference: np.ndarray    # (N,) max over the actuators |act_C - act_Py|, in their unit
    actuator_units: tuple = ()

    @property
    def max_position_difference_m(self) -> float:
        return float(self.position_difference_m.max())

    @property
    def max_actuator_difference(self) -> float:
        return float(self.actuator_difference.max())


def sil_comparison(design, c_controller=None, python_result=None) -> SilData:
    """Simulate ``design`` with the Python controller and with the C one (compiled if not given).

    Parameters
    ----------
    design : Design
        The design whose scenario both runs simulate.
    c_controller : CController, optional
        The compiled C controller; default: ``design`` exported and compiled.
    python_result : SimulationResult, optional
        The Python run, if already simulated.

    Returns
    -------
    SilData
    """

    py = python_result if python_result is not None else simulate(design)
    ctrl = c_controller if c_controller is not None else CController(design)
    c = simulate(design, ctrl)
    return SilData(py.t, py.ref[:, :2], py.state, c.state, py.actuators, c.actuators,
                   np.hypot(*(c.state[:, :2] - py.state[:, :2]).T),
                   np.abs(c.actuators - py.actuators).max(axis=1))
