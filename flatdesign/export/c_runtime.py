"""Compile an exported C controller and run it from Python (software in the loop).

The export is compiled into a shared library through the package's one compile
cache (:mod:`flatdesign.compile_cache`), so a test session compiles each variant
once and parallel workers share the result.

:class:`CController` loads an export of any plant with :mod:`ctypes` and offers the
same ``reset(prolongation)`` / ``step(plant_state, ref, disturbance) -> (actuators, flags)``
interface as :class:`flatdesign.control.controller.SampledController`, so
:func:`flatdesign.simulation.simulator.simulate` can drive the compiled controller.

The disturbance goes to the exported ``fd_step_plant_disturbed`` entry point (the
additive disturbance ``n`` of Fig. 12), so disturbed scenarios run the same
arithmetic in C and in Python; ``fd_step_plant`` is it with zeros.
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
import shutil
import tempfile
from pathlib import Path

import numpy as np

from flatdesign import compile_cache
from flatdesign.control.controller import AGE_NEVER, OVERFLOW_LIMIT
from flatdesign.errors import ExportError, ParameterError
from flatdesign.export.c_export import MANIFEST, copy_runtime_template, export_c
from flatdesign.export.out_dir import is_incomplete, read_manifest

__all__ = ["CController", "FD_OK", "FD_SATURATED", "FD_SINGULAR", "FD_BAD_INPUT"]

FD_OK, FD_SATURATED, FD_SINGULAR, FD_LIMIT_EXCEEDED, FD_BAD_INPUT = 0, 1, 2, 4, -1


def _export_dir_of(source, use_float: bool) -> tuple[Path, tempfile.TemporaryDirectory | None]:
    if isinstance(source, (str, Path)) and (Path(source) / MANIFEST).is_file():
        return Path(source), None
    tmp = tempfile.TemporaryDirectory(prefix="flatdesign-export-")
    try:
        # A simulation tool, not firmware: any design may be compiled (the header says if uncertified).
        export_c(source, Path(tmp.name) / "export", use_float=use_float, allow_uncertified=True,
                 allow_infeasible=True, allow_unproved=True)
    except BaseException:
        tmp.cleanup()
        raise
    return Path(tmp.name) / "export", tmp


_DIMENSIONS = ("plant_state_size", "flat_outputs", "order", "reference_size", "actuators",
               "prolongation_states", "outer_order", "state_size")


class CController:
    """The exported C controller of any plant, compiled for the host and called via ctypes.

    Parameters
    ----------
    source : path-like, Design or str
        An export directory (with ``flatdesign_export.json``), or anything
        :func:`flatdesign.export.c_export.export_c` accepts (exported to a temporary
        directory, with ``allow_uncertified`` and ``allow_infeasible``: this is a simulation tool).
    use_float : bool
        Export in single precision (ignored for an existing export directory,
        whose manifest says which precision it has).
    cc : str, optional
        Compiler; default ``$CC`` or ``cc``.
    cflags : sequence of str, optional
        Compiler flags (default :data:`flatdesign.compile_cache.MATCHING_CFLAGS`).

    Attributes
    ----------
    status : int
        Return code of the last step (``FD_OK``, a mask of
        ``FD_SATURATED | FD_SINGULAR``, or ``FD_BAD_INPUT``).
    last_valid : bool
        ``status != FD_BAD_INPUT`` (the name of
        :attr:`flatdesign.control.controller.SampledController.last_valid`).
    dimensions : dict
        The header's sizes (``plant_state_size``, ``flat_outputs``, ``order``,
        ``reference_size``, ``actuators``, ``prolongation_states``, ``outer_order``,
        ``state_size``).
    """

    def __init__(self, source, use_float: bool = False, cc: str | None = None, cflags=None):
        export_dir, tmp = _export_dir_of(source, use_float)
        try:
            if is_incomplete(export_dir):
                raise ExportError(f"source: {export_dir} is an incomplete export (an export-c "
                                  "run failed half-way, or its manifest is missing); export it again")
            manifest = read_manifest(export_dir)
            self.use_float = bool(manifest.get("float", False))
            shim = Path(tempfile.mkdtemp(prefix="flatdesign-shim-"))
            try:
                copy_runtime_template("runtime_shim.c", shim / "runtime_shim.c")
                sources = sorted(export_dir.glob("*.c")) + [shim / "runtime_shim.c"]
                # MATCHING_CFLAGS (-ffp-contract=off: no fused multiply-add): the compiled step performs
                # the same roundings as CasADi's virtual machine on every architecture.
                self.library_path = compile_cache.build_shared(sources, [export_dir],
                                                               cflags or compile_cache.MATCHING_CFLAGS, cc)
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
        lib.fdrt_real_size.restype = lib.fdrt_dimensions.restype = ctypes.c_int
        lib.fdrt_dimensions.argtypes = [ptr]
        lib.fd_init_state.argtypes = [ptr, ptr]
        lib.fd_init_state.restype = None
        lib.fd_step_plant.argtypes = [ptr, ptr, ptr, ptr]
        lib.fd_step_plant_disturbed.argtypes = [ptr, ptr, ptr, ptr, ptr]
        lib.fd_step_plant.restype = lib.fd_step_plant_disturbed.restype = ctypes.c_int
        lib.fd_state_get.argtypes = lib.fd_state_set.argtypes = [ptr, ptr]
        lib.fd_state_set.restype = ctypes.c_int
        lib.fd_reference.argtypes = [real, ptr]
        lib.fd_reference.restype = None
        lib.fdrt_step_many.argtypes = [ctypes.c_int] + [ptr] * 7
        if lib.fdrt_real_size() != np.dtype(self.dtype).itemsize:
            raise ExportError("compiled fd_real does not match the export manifest's precision")
        dims = (ctypes.c_int * 8)()
        lib.fdrt_dimensions(dims)
        self.dimensions = dict(zip(_DIMENSIONS, dims))
        self._lib = lib
        self._state = ctypes.create_string_buffer(lib.fdrt_state_size())
        self.state_size = self.dimensions["state_size"]
        d = self.dimensions
        self._x = np.zeros(d["plant_state_size"], self.dtype)
        self._ref = np.zeros(d["reference_size"], self.dtype)
        self._dist = np.zeros(d["flat_outputs"], self.dtype)
        self._act = np.zeros(d["actuators"], self.dtype)
        self._zeta = np.zeros(max(1, d["prolongation_states"]), self.dtype)
        # Pointers cached once: ctypes' data_as costs microseconds per call,
        # which dominates a per-sample loop over a whole 300 s scenario.
        self._state_p = ctypes.cast(self._state, ctypes.c_void_p)
        self._x_p, self._ref_p, self._dist_p, self._act_p, self._zeta_p = (
            self._ptr(a) for a in (self._x, self._ref, self._dist, self._act, self._zeta))
        self.status = FD_OK
        self.reset()

    @property
    def last_valid(self) -> bool:
        """False after a call rejected with ``FD_BAD_INPUT`` (NaN/Inf, overflow or an outlier)."""
        return self.status != FD_BAD_INPUT

    def _ptr(self, arr):
        return arr.ctypes.data_as(ctypes.c_void_p)

    def reset(self, prolongation=None) -> None:
        """``fd_init_state``: start with the prolongation states ``prolongation`` (None: zeros).

        One number is accepted for a plant with one prolongation state (the
        an initial speed in m/s).
        """
        n = self.dimensions["prolongation_states"]
        values = np.zeros(n) if prolongation is None else np.atleast_1d(np.asarray(prolongation, dtype=float))
        if values.shape != (n,):
            raise ParameterError(f"prolongation: expected {n} values, got {values.size}")
        if not np.all(np.isfinite(values)):
            raise ParameterError(f"prolongation: expected finite values, got {values.tolist()}")
        self._zeta[:n] = values
        self._lib.fd_init_state(self._state, self._zeta_p)
        self.status = FD_OK

    @property
    def state(self) -> np.ndarray:
        """Controller state ``[zeta, xi, y_last, age]`` (a copy, in float64)."""
        out = np.zeros(self.state_size, self.dtype)
        self._lib.fd_state_get(self._state, self._ptr(out))
        return out.astype(float)

    @state.setter
    def state(self, value) -> None:
        arr = np.ascontiguousarray(value, dtype=self.dtype).reshape(self.state_size)
        if self._lib.fd_state_set(self._state, self._ptr(arr)) != FD_OK:
            raise ParameterError(f"state: expected entries below {OVERFLOW_LIMIT:g} in magnitude (finite) and an age in "
                                 f"[0, {AGE_NEVER:g}], got {arr.astype(float).tolist()} (fd_state_set refused it, "
                                 "the state is unchanged)")

    def state_bytes(self) -> bytes:
        """Raw bytes of the C ``fd_state`` (to check that a call left it unchanged)."""
        return self._state.raw

    def step(self, plant_state, ref, disturbance=None):
        """One ``fd_step_plant_disturbed`` call; returns ``(actuators, flags [saturated, singular])``."""
        self._x[:] = plant_state
        self._ref[:] = ref
        self._dist[:] = 0.0 if disturbance is None else disturbance
        code = self._lib.fd_step_plant_disturbed(self._state_p, self._x_p, self._ref_p, self._dist_p, self._act_p)
        self.status = code
        flags = np.array([code >= 0 and bool(code & FD_SATURATED),
                          code >= 0 and bool(code & FD_SINGULAR)])
        return self._act.astype(float), flags

    def step_plain(self, plant_state, ref):
        """``fd_step_plant`` (no disturbance input); returns ``(actuators, code)``."""
        self._x[:] = plant_state
        self._ref[:] = ref
        code = self._lib.fd_step_plant(self._state_p, self._x_p, self._ref_p, self._act_p)
        self.status = code
        return self._act.astype(float), code

    def reference(self, t) -> np.ndarray:
        """``fd_reference(t)``: the design's reference jet at ``t`` as the export computes it."""
        out = np.zeros(self.dimensions["reference_size"], self.dtype)
        self._lib.fd_reference(float(t), self._ptr(out))
        return out.astype(float)

    def step_many(self, state, plant_state, ref, disturbance=None):
        """Independent steps from given states, one C loop.

        Parameters are row-major arrays ``(N, state_size)``, ``(N, plant_state_size)``,
        ``(N, reference_size)``, ``(N, flat_outputs)``. Returns ``(state_next, actuators, codes)``.
        """
        d = self.dimensions

        def rows(x, width):
            return np.ascontiguousarray(np.asarray(x, dtype=self.dtype).reshape(-1, width))
        v, x, r = rows(state, self.state_size), rows(plant_state, d["plant_state_size"]), rows(ref, d["reference_size"])
        n = v.shape[0]
        dist = rows(np.zeros((n, d["flat_outputs"])) if disturbance is None else disturbance, d["flat_outputs"])
        if not (x.shape[0] == r.shape[0] == dist.shape[0] == n):
            raise ParameterError("step_many: expected the same number of rows in every input")
        v_next = np.zeros_like(v)
        act = np.zeros((n, d["actuators"]), self.dtype)
        codes = np.zeros(n, np.intc)
        self._lib.fdrt_step_many(n, *(self._ptr(a) for a in (v, x, r, dist, v_next, act, codes)))
        return v_next.astype(float), act.astype(float), codes
