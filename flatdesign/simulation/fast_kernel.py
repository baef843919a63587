"""Compiled closed-loop simulation kernel for Monte Carlo sweeps.

One closed-loop sample is a single CasADi SX function composed from the
derived pieces (no formula is written here): the controller step of
:func:`flatdesign.control.controller.controller_step_function` on the *measured* pose
``pose + noise``, then ``substeps`` fixed RK4 steps of model B
(:func:`flatdesign.control.inner_loop.model_b_function`) with the wheel speeds held
(zero-order hold) and the *plant's* ``(r, d)`` as an input, so the plant may
differ from the controller's model.

CasADi writes that function as C; a small hand-written C loop runs it over
all samples of one simulation. The pair is compiled with the C runtime's flags
(:data:`flatdesign.compile_cache.MATCHING_CFLAGS`: ``-O2 -ffp-contract=off``) through the
package's compile cache (:mod:`flatdesign.compile_cache`: keyed by content,
``$FLATDESIGN_CACHE_DIR``, safe under concurrent builds) and called via ctypes,
which releases the GIL: threads run simulations on all cores in parallel.

Examples
--------
>>> import numpy as np
>>> from flatdesign.control.controller import ControllerConfig
>>> from flatdesign.control.outer_loop import discretize, pd_loop
>>> kernel = FastKernel(ControllerConfig(0.033, 0.16, 6.67, discretize(pd_loop(1.0, 2.0), 0.01)))
>>> ref = np.zeros((100, 6)); ref[:, 2] = 0.1; ref[:, 0] = 0.1 * 0.01 * np.arange(100)
>>> out = kernel.run(ref, [0.0, 0.0, 0.0], [0.033, 0.16], initial_speed=0.1)
>>> out.poses.shape, bool(abs(out.poses[-1, 0] - 0.1) < 1e-9)
((101, 3), True)
"""

from __future__ import annotations

import ctypes
import threading
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from flatdesign.compile_cache import MATCHING_CFLAGS, build_shared_from_source
from flatdesign.errors import ParameterError
from flatdesign.validation import check_int

__all__ = ["FastKernel", "KernelOutput", "closed_loop_step_function",
           "compile_library"]

#: The C runtime's flags (``-ffp-contract=off``: the same roundings as CasADi, hence as the simulator).
CFLAGS = MATCHING_CFLAGS
_FUNC = "fd_closed_loop_step"
_LOCK = threading.Lock()
_LIBS: dict = {}


def closed_loop_step_function(config, substeps: int = 4) -> ca.Function:
    """One sample of the closed loop as a CasADi function.

    ``fd_closed_loop_step(state, pose, ref, noise, disturbance, plant) ->
    (state_next, pose_next, wheels, flags)`` where ``pose`` is the true pose
    at ``t_k``, ``noise`` (3) is added to it before the controller sees it,
    ``disturbance`` (2) is the acceleration disturbance of Fig. 12 and
    ``plant = [r, d]`` are the plant's true parameters.

    Parameters
    ----------
    config : flatdesign.control.controller.ControllerConfig
    substeps : int
        RK4 steps per sample period (each of length ``Ts / substeps``); 4 is
        the accurate simulator's default.

    Examples
    --------
    >>> from flatdesign.control.controller import ControllerConfig
    >>> from flatdesign.control.outer_loop import discretize, pd_loop
    >>> f = closed_loop_step_function(ControllerConfig(0.033, 0.16, 6.67, discretize(pd_loop(1.0, 2.0), 0.01)))
    >>> f.name_out()
    ['state_next', 'pose_next', 'wheels', 'flags']
    """
    from flatdesign.simulation.simulator import plant_step_function
    substeps = check_int("substeps", substeps)
    step = config.step_function
    # The accurate simulator's own RK4 function: the same arithmetic, not a copy.
    rk4 = plant_step_function(config.sample_time, substeps)
    state = ca.SX.sym("state", config.state_size)
    pose = ca.SX.sym("pose", 3)
    ref = ca.SX.sym("ref", 6)
    noise = ca.SX.sym("noise", 3)
    dist = ca.SX.sym("disturbance", 2)
    plant = ca.SX.sym("plant", 2)
    # An invalid (overflowing) step already gives state_next = state and zero wheels/flags:
    # the robot coasts one sample with stopped wheels, as with the C controller.
    state_next, wheels, flags, _, _ = step(state, pose + noise, ref, dist)
    x = rk4(pose, wheels, plant)
    # Common-subexpression elimination only shares identical nodes: same
    # operations, same rounding, fewer sin/cos calls in the generated C.
    outs = ca.cse([state_next, x, wheels, flags])
    return ca.Function(_FUNC, [state, pose, ref, noise, dist, plant], outs,
                       ["state", "pose", "ref", "noise", "disturbance", "plant"],
                       ["state_next", "pose_next", "wheels", "flags"])


# The time loop is deliberately tiny: everything model-specific is in the
# generated function, so this C never needs to change with the derivation.
_LOOP_C = r"""
#include <string.h>
#include <math.h>

/* Runs K samples. ref: K x 6, noise: K x 3 or NULL, dist: K x 2 or NULL,
   plant: 2, state: NS (in: initial, out: final), poses: (K+1) x 3 with
   row 0 set by the caller, wheels: K x 2 or NULL, flags: K x 2 or NULL.
   Returns 0, or k+1 when the pose became non-finite at sample k (the run
   stops there; later rows are left untouched). */
int fd_run(long K, const double* ref, const double* noise, const double* dist,
           const double* plant, double* state, double* poses, double* wheels, double* flags) {
  const casadi_real* arg[FD_SZ_ARG + 1];
  casadi_real* res[FD_SZ_RES + 1];
  casadi_int iw[FD_SZ_IW + 1];
  casadi_real w[FD_SZ_W + 1];
  double state_next[FD_NS + 1], wtmp[2], ftmp[2];
  static const double zeros[3] = {0.0, 0.0, 0.0};
  long k;
  for (k = 0; k < K; ++k) {
    double* p1 = poses + 3 * (k + 1);
    arg[0] = state; arg[1] = poses + 3 * k; arg[2] = ref + 6 * k;
    arg[3] = noise ? noise + 3 * k : zeros; arg[4] = dist ? dist + 2 * k : zeros; arg[5] = plant;
    res[0] = state_next; res[1] = p1;
    res[2] = wheels ? wheels + 2 * k : wtmp; res[3] = flags ? flags + 2 * k : ftmp;
    if (FD_FUNC(arg, res, iw, w, 0)) return (int)(k + 1);
    memcpy(state, state_next, sizeof(double) * FD_NS);
    if (!(isfinite(p1[0]) && isfinite(p1[1]) && isfinite(p1[2]))) return (int)(k + 1);
  }
  return 0;
}
"""


def kernel_source(config, substeps: int = 4) -> str:
    """C source of the closed-loop kernel (generated step + time loop).

    Examples
    --------
    >>> from flatdesign.control.controller import ControllerConfig
    >>> from flatdesign.control.outer_loop import discretize, pd_loop
    >>> "fd_run" in kernel_source(ControllerConfig(0.033, 0.16, 6.67, discretize(pd_loop(1.0, 2.0), 0.01)))
    True
    """
    f = closed_loop_step_function(config, substeps)
    gen = ca.CodeGenerator("fd_kernel.c", {"with_header": False, "casadi_real": "double",
                                           "casadi_int": "long long int"})
    gen.add(f)
    body = gen.dump()
    defines = (f"#define FD_SZ_ARG {f.sz_arg()}\n#define FD_SZ_RES {f.sz_res()}\n"
               f"#define FD_SZ_IW {f.sz_iw()}\n#define FD_SZ_W {f.sz_w()}\n"
               f"#define FD_NS {config.state_size}\n#define FD_FUNC {_FUNC}\n")
    return body + "\n" + defines + _LOOP_C


def compile_library(source: str, compiler: str | None = None) -> Path:
    """Compile ``source`` into a shared library through the package's compile cache.

    Examples
    --------
    >>> p = compile_library("int fd_answer(void) { return 42; }")
    >>> import ctypes; ctypes.CDLL(str(p)).fd_answer()
    42
    """
    return build_shared_from_source(source, "fd_kernel", cflags=CFLAGS, cc=compiler)


@dataclass(frozen=True, eq=False)
class KernelOutput:
    """One kernel run: ``poses`` (K+1, 3) at ``t_k``, ``wheels`` and ``flags`` (K, 2).

    ``failed_at`` is the sample index where the pose became non-finite (rows
    after it are NaN), or ``None``.
    """

    poses: np.ndarray
    wheels: np.ndarray
    flags: np.ndarray
    final_state: np.ndarray
    failed_at: int | None


def _rows(name, value, width, K, optional=False):
    if value is None and optional:
        return None
    arr = np.ascontiguousarray(value, dtype=float)
    if arr.shape != (K, width):
        raise ParameterError(f"{name}: expected shape ({K}, {width}), got {arr.shape}")
    return arr


_DP = ctypes.POINTER(ctypes.c_double)


def _ptr(arr):
    return None if arr is None else arr.ctypes.data_as(_DP)


class FastKernel:
    """Compiled closed loop for one controller configuration.

    Parameters
    ----------
    config : flatdesign.control.controller.ControllerConfig
        Controller (its gains are compiled in as constants).
    substeps : int
        RK4 steps of model B per sample period (simulator default 4).

    Examples
    --------
    >>> from flatdesign.control.controller import ControllerConfig
    >>> from flatdesign.control.outer_loop import discretize, pd_loop
    >>> FastKernel(ControllerConfig(0.033, 0.16, 6.67, discretize(pd_loop(1.0, 2.0), 0.01)), substeps=2).substeps
    2
    """

    def __init__(self, config, substeps: int = 4):
        self.config = config
        self.substeps = check_int("substeps", substeps)
        source = kernel_source(config, self.substeps)
        with _LOCK:
            path = compile_library(source)
            lib = _LIBS.get(path)
            if lib is None:
                lib = ctypes.CDLL(str(path))
                lib.fd_run.restype = ctypes.c_int
                lib.fd_run.argtypes = [ctypes.c_long] + [_DP] * 8
                _LIBS[path] = lib
        self.library_path = path
        self._run = lib.fd_run

    @property
    def sample_time(self) -> float:
        return self.config.sample_time

    def run(self, ref, pose0, plant, initial_speed=0.0, noise=None, disturbance=None,
            initial_state=None, record_inputs=True) -> KernelOutput:
        """Simulate ``K = len(ref)`` samples; thread-safe, releases the GIL.

        Parameters
        ----------
        ref : array (K, 6)
            ``[p_d, p_d', p_d'']`` at ``t_k = k Ts``.
        pose0 : array (3,)
            True initial pose ``(x, y, theta)``.
        plant : array (2,)
            The plant's true ``(r, d)``.
        initial_speed : float
            Initial prolongation state ``u``.
        noise, disturbance : array (K, 3), (K, 2) or None
            Measurement noise on the pose and acceleration disturbance, per sample.
        initial_state : array or None
            Full controller state; overrides ``initial_speed``.
        record_inputs : bool
            Return wheel speeds and flags (else they are not stored).
        """
        ref = np.ascontiguousarray(ref, dtype=float)
        if ref.ndim != 2 or ref.shape[1] != 6:
            raise ParameterError(f"ref: expected shape (K, 6), got {ref.shape}")
        K = ref.shape[0]
        noise = _rows("noise", noise, 3, K, optional=True)
        disturbance = _rows("disturbance", disturbance, 2, K, optional=True)
        plant = np.ascontiguousarray(plant, dtype=float).reshape(-1)
        if plant.shape != (2,) or not np.all(np.isfinite(plant)) or np.any(plant <= 0):
            raise ParameterError(f"plant: expected positive finite (r, d), got {plant!r}")
        state = (self.config.initial_state(float(initial_speed)) if initial_state is None
                 else np.array(initial_state, dtype=float).reshape(-1))
        if state.shape != (self.config.state_size,):
            raise ParameterError(f"initial_state: expected {self.config.state_size} values, got {state.shape}")
        state = np.ascontiguousarray(state)
        poses = np.full((K + 1, 3), np.nan)
        poses[0] = np.asarray(pose0, dtype=float).reshape(3)
        wheels = np.full((K, 2), np.nan) if record_inputs else None
        flags = np.zeros((K, 2)) if record_inputs else None
        code = self._run(K, _ptr(ref), _ptr(noise), _ptr(disturbance), _ptr(plant), _ptr(state),
                         _ptr(poses), _ptr(wheels), _ptr(flags))
        failed_at = int(code) - 1 if code else None
        return KernelOutput(poses, wheels, flags, state, failed_at)
