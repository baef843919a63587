"""Compile an exported C controller and run it from Python (software in the loop).

:func:`build_shared` compiles C sources into a shared library through the
package's one compile cache (:mod:`flatdesign.compile_cache`), so a test
session compiles each variant once and parallel workers share the result.

:class:`CController` loads an export with :mod:`ctypes` and offers the same
``reset(initial_speed)`` / ``step(pose, ref, disturbance) -> (wheels, flags)``
interface as :class:`flatdesign.control.controller.SampledController`, so
:func:`flatdesign.simulation.simulator.simulate` can drive the compiled controller.

The disturbance goes to the exported ``fd_step_disturbed`` entry point (the
additive acceleration ``n`` of Fig. 12), so disturbed scenarios run the same
arithmetic in C and in Python; ``fd_step`` is ``fd_step_disturbed`` with zeros.
A small shim (``export/templates/runtime_shim.c``, never part of the export) reads
and writes the opaque-to-Python state and steps many points in one call.

Examples
--------
>>> from flatdesign.export.c_runtime import CController
>>> ctrl = CController("default")                    # doctest: +SKIP
>>> ctrl.reset(0.1); ctrl.step([1.7, -0.2, 1.57], [1.5, 0, 0, 0.15, -0.015, 0])  # doctest: +SKIP
"""

from __future__ import annotations

import ctypes
import json
import shutil
import tempfile
from pathlib import Path

import numpy as np

from flatdesign import compile_cache
from flatdesign.export.c_export import MANIFEST, copy_runtime_template, export_c
from flatdesign.compile_cache import cache_dir, find_compiler  # noqa: F401 (re-exported)
from flatdesign.errors import ExportError, ParameterError

__all__ = ["CController", "FD_OK", "FD_SATURATED", "FD_SINGULAR", "FD_BAD_INPUT",
           "build_shared", "cache_dir", "find_compiler"]

FD_OK, FD_SATURATED, FD_SINGULAR, FD_BAD_INPUT = 0, 1, 2, -1
# -ffp-contract=off: no fused multiply-add, so the compiled step performs the
# same roundings as CasADi's virtual machine on every architecture.
DEFAULT_CFLAGS = compile_cache.MATCHING_CFLAGS


def build_shared(sources, include_dirs=(), cflags=DEFAULT_CFLAGS, cc: str | None = None,
                 ldflags=("-lm",), name: str = "libfd") -> Path:
    """:func:`flatdesign.compile_cache.build_shared` with this runtime's default flags."""
    return compile_cache.build_shared(sources, include_dirs, cflags, cc, ldflags, name)


def _export_dir_of(source, use_float: bool) -> tuple[Path, tempfile.TemporaryDirectory | None]:
    if isinstance(source, (str, Path)) and (Path(source) / MANIFEST).is_file():
        return Path(source), None
    tmp = tempfile.TemporaryDirectory(prefix="flatdesign-export-")
    export_c(source, Path(tmp.name) / "export", use_float=use_float)
    return Path(tmp.name) / "export", tmp


class CController:
    """The exported C controller, compiled for the host and called via ctypes.

    Parameters
    ----------
    source : path-like, Design, ControllerConfig or str
        An export directory (with ``flatdesign_export.json``), or anything
        :func:`flatdesign.export.c_export.export_c` accepts (exported to a temp dir).
    use_float : bool
        Export in single precision (ignored for an existing export directory,
        whose manifest says which precision it has).
    cc : str, optional
        Compiler; default ``$CC`` or ``cc``.
    cflags : sequence of str, optional
        Compiler flags (default ``-std=c99 -O2 -fPIC -ffp-contract=off``).

    Attributes
    ----------
    status : int
        Return code of the last ``fd_step`` (``FD_OK``, a mask of
        ``FD_SATURATED | FD_SINGULAR``, or ``FD_BAD_INPUT``).
    last_valid : bool
        ``status != FD_BAD_INPUT`` (the name of
        :attr:`flatdesign.control.controller.SampledController.last_valid`).
    """

    def __init__(self, source, use_float: bool = False, cc: str | None = None, cflags=None):
        export_dir, tmp = _export_dir_of(source, use_float)
        try:
            manifest = json.loads((export_dir / MANIFEST).read_text())
            if manifest.get("complete", True) is not True:
                raise ExportError(f"source: {export_dir} is an incomplete export (an export-c "
                                  "run failed half-way); export it again")
            self.use_float = bool(manifest.get("float", False))
            shim = Path(tempfile.mkdtemp(prefix="flatdesign-shim-"))
            try:
                copy_runtime_template("runtime_shim.c", shim / "runtime_shim.c")
                sources = sorted(export_dir.glob("*.c")) + [shim / "runtime_shim.c"]
                self.library_path = build_shared(sources, [export_dir], cflags or DEFAULT_CFLAGS, cc)
            finally:
                shutil.rmtree(shim, ignore_errors=True)
        finally:
            if tmp is not None:
                tmp.cleanup()
        self.export_dir = export_dir if tmp is None else None
        self.dtype = np.float32 if self.use_float else np.float64
        real = ctypes.c_float if self.use_float else ctypes.c_double
        lib = ctypes.CDLL(str(self.library_path))
        ptr = ctypes.c_void_p
        lib.fdrt_state_size.restype = ctypes.c_size_t
        lib.fdrt_real_size.restype = lib.fdrt_state_len.restype = ctypes.c_int
        lib.fd_init.argtypes = [ptr, real]
        lib.fd_init.restype = None
        lib.fd_step.argtypes = [ptr, ptr, ptr, ptr]
        lib.fd_step_disturbed.argtypes = [ptr, ptr, ptr, ptr, ptr]
        lib.fd_step.restype = lib.fd_step_disturbed.restype = ctypes.c_int
        lib.fdrt_state_get.argtypes = lib.fdrt_state_set.argtypes = [ptr, ptr]
        lib.fdrt_step_many.argtypes = [ctypes.c_int] + [ptr] * 7
        if lib.fdrt_real_size() != np.dtype(self.dtype).itemsize:
            raise ExportError("compiled fd_real does not match the export manifest's precision")
        self._lib = lib
        self._state = ctypes.create_string_buffer(lib.fdrt_state_size())
        self.state_size = self._read_state_size()
        self._pose = np.zeros(3, self.dtype)
        self._ref = np.zeros(6, self.dtype)
        self._dist = np.zeros(2, self.dtype)
        self._wheel = np.zeros(2, self.dtype)
        # Pointers cached once: ctypes' data_as costs microseconds per call,
        # which dominates a per-sample loop over a whole 300 s scenario.
        self._state_p = ctypes.cast(self._state, ctypes.c_void_p)
        self._pose_p, self._ref_p, self._dist_p, self._wheel_p = (
            self._ptr(a) for a in (self._pose, self._ref, self._dist, self._wheel))
        self.status = FD_OK
        self.reset(0.0)

    @property
    def last_valid(self) -> bool:
        """False after a call rejected with ``FD_BAD_INPUT`` (NaN/Inf or overflow)."""
        return self.status != FD_BAD_INPUT

    def _read_state_size(self) -> int:
        return int(self._lib.fdrt_state_len())

    def _ptr(self, arr):
        return arr.ctypes.data_as(ctypes.c_void_p)

    def reset(self, initial_speed: float = 0.0) -> None:
        """``fd_init``: start at speed ``initial_speed`` (m/s) with zero outer-loop state."""
        if not np.isfinite(initial_speed):
            raise ParameterError(f"initial_speed: expected a finite speed in m/s, got {initial_speed!r}")
        self._lib.fd_init(self._state, float(initial_speed))
        self.status = FD_OK

    @property
    def state(self) -> np.ndarray:
        """Controller state ``[u, xi_x, xi_y]`` (a copy, in float64)."""
        out = np.zeros(self.state_size, self.dtype)
        self._lib.fdrt_state_get(self._state, self._ptr(out))
        return out.astype(float)

    @state.setter
    def state(self, value) -> None:
        arr = np.ascontiguousarray(value, dtype=self.dtype).reshape(self.state_size)
        self._lib.fdrt_state_set(self._state, self._ptr(arr))

    def state_bytes(self) -> bytes:
        """Raw bytes of the C ``fd_state`` (to check that a call left it unchanged)."""
        return self._state.raw

    def step(self, pose, ref, disturbance=(0.0, 0.0)):
        """One ``fd_step_disturbed`` call; returns ``(wheels (2,), flags [saturated, singular])``."""
        self._pose[:] = pose
        self._ref[:] = ref
        self._dist[:] = disturbance
        code = self._lib.fd_step_disturbed(self._state_p, self._pose_p, self._ref_p,
                                           self._dist_p, self._wheel_p)
        self.status = code
        flags = np.array([code >= 0 and bool(code & FD_SATURATED),
                          code >= 0 and bool(code & FD_SINGULAR)])
        return self._wheel.astype(float), flags

    def step_plain(self, pose, ref):
        """``fd_step`` (no disturbance input); returns ``(wheels, code)``."""
        self._pose[:] = pose
        self._ref[:] = ref
        code = self._lib.fd_step(self._state_p, self._pose_p, self._ref_p, self._wheel_p)
        self.status = code
        return self._wheel.astype(float), code

    def step_many(self, state, pose, ref, disturbance=None):
        """Independent steps from given states, one C loop.

        Parameters are row-major arrays ``(N, state_size)``, ``(N, 3)``,
        ``(N, 6)``, ``(N, 2)``. Returns ``(state_next, wheels, codes)``.
        """
        def rows(x, width):
            return np.ascontiguousarray(np.asarray(x, dtype=self.dtype).reshape(-1, width))
        x, p, r = rows(state, self.state_size), rows(pose, 3), rows(ref, 6)
        n = x.shape[0]
        d = rows(np.zeros((n, 2)) if disturbance is None else disturbance, 2)
        if not (p.shape[0] == r.shape[0] == d.shape[0] == n):
            raise ParameterError("step_many: expected the same number of rows in every input")
        x_next = np.zeros_like(x)
        wheels = np.zeros((n, 2), self.dtype)
        codes = np.zeros(n, np.intc)
        self._lib.fdrt_step_many(n, *(self._ptr(a) for a in (x, p, r, d, x_next, wheels, codes)))
        return x_next.astype(float), wheels.astype(float), codes
