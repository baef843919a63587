"""Software in the loop: the exported C controller against the Python one.

* :func:`build_export` -- build an export directory (``make`` with its own
  Makefile, or ``cc`` directly when ``make`` is missing) with the strict flags
  :data:`STRICT_CFLAGS` (any warning is an error), optionally build and run
  the closed-loop example; raises :class:`~flatdesign.errors.ExportError` on
  any failure, with the compiler's diagnostics.
* :func:`sil_data` / :func:`sil_plot` -- simulate one design twice on the same
  plant, once with the Python/CasADi controller and once with the compiled C
  controller (:class:`flatdesign.export.c_runtime.CController`) in its place, and
  compare the trajectories, wheel speeds and their differences.

Examples
--------
>>> import dataclasses
>>> from flatdesign.simulation.design import load_design
>>> data = sil_data(dataclasses.replace(load_design("default"), duration=1.0))  # doctest: +SKIP
>>> data.max_position_difference_m < 1e-9  # doctest: +SKIP
True
"""

from __future__ import annotations

import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flatdesign.errors import ExportError

__all__ = ["STRICT_CFLAGS", "build_export", "SilData", "sil_data", "sil_plot"]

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

    Returns the build log (commands and their output). Raises
    :class:`~flatdesign.errors.ExportError` if a command fails or prints a warning
    (``-Werror``).
    """
    from flatdesign.compile_cache import find_compiler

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
    """Python and C runs of one design on the same plant, row ``k`` = time ``t[k]``."""

    t: np.ndarray
    reference: np.ndarray          # (N, 2)
    python_pose: np.ndarray        # (N, 3)
    c_pose: np.ndarray             # (N, 3)
    python_wheels: np.ndarray      # (N, 2)
    c_wheels: np.ndarray           # (N, 2)
    position_difference_m: np.ndarray   # (N,) |p_C - p_Py|
    wheel_difference_rad_s: np.ndarray  # (N,) max over wheels |w_C - w_Py|

    @property
    def max_position_difference_m(self) -> float:
        return float(self.position_difference_m.max())

    @property
    def max_wheel_difference_rad_s(self) -> float:
        return float(self.wheel_difference_rad_s.max())


def sil_data(design, c_controller=None, python_result=None) -> SilData:
    """Simulate ``design`` with the Python controller and with the C one (compiled if not given)."""
    from flatdesign.export.c_runtime import CController
    from flatdesign.simulation.simulator import simulate

    py = python_result if python_result is not None else simulate(design)
    ctrl = c_controller if c_controller is not None else CController(design)
    c = simulate(design, ctrl)
    return SilData(py.t, py.ref[:, :2], py.pose, c.pose, py.wheels, c.wheels,
                   np.hypot(*(c.pose[:, :2] - py.pose[:, :2]).T),
                   np.abs(c.wheels - py.wheels).max(axis=1))


def sil_plot(data: SilData, t_max: float | None = None):
    """Three panels: both trajectories, ``|p_C - p_Py|`` and ``|w_C - w_Py|`` over time."""
    from flatdesign.report.figures import new_figure
    fig, axes = new_figure(1, 3, figsize=(14, 4.2))
    keep = data.t <= (t_max if t_max is not None else data.t[-1])
    ax = axes[0]
    ax.plot(data.reference[keep, 0], data.reference[keep, 1], "k:", label="reference")
    ax.plot(data.python_pose[keep, 0], data.python_pose[keep, 1], lw=3, alpha=0.5, label="Python controller")
    ax.plot(data.c_pose[keep, 0], data.c_pose[keep, 1], "--", label="C controller")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(fontsize=8)
    for ax, values, label, title in (
            (axes[1], data.position_difference_m, "|p_C - p_Py| (m)",
             f"position difference, max {data.max_position_difference_m:.2e} m"),
            (axes[2], data.wheel_difference_rad_s, "max |w_C - w_Py| (rad/s)",
             f"wheel-speed difference, max {data.max_wheel_difference_rad_s:.2e} rad/s")):
        ax.plot(data.t[keep], values[keep])
        ax.set_xlabel("t (s)")
        ax.set_ylabel(label)
        ax.set_title(title, fontsize=10)
        if not np.any(values[keep]):
            ax.text(0.5, 0.5, "identical at every sample", transform=ax.transAxes, ha="center")
    return fig
