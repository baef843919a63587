"""Compiled closed-loop simulation kernel for Monte Carlo sweeps.

One closed-loop sample is a single CasADi SX function composed from the
derived pieces (no formula is written here): the controller step of
:func:`flatdesign.control.controller.controller_step_function` on the
*measured* state ``x + noise``, then ``substeps`` fixed RK4 steps of the
actuated plant (:func:`flatdesign.simulation.simulator.plant_step_function`)
with the actuators held (zero-order hold) and the *plant's* parameters as an
input, so the plant may differ from the controller's model.

CasADi writes that function as C; a small hand-written C loop runs it over
all samples of one simulation. The pair is compiled with the C runtime's flags
(:data:`flatdesign.compile_cache.MATCHING_CFLAGS`: ``-O2 -ffp-contract=off``) through the
package's compile cache (:mod:`flatdesign.compile_cache`: keyed by content,
``$FLATDESIGN_CACHE_DIR``, safe under concurrent builds) and called via ctypes,
which releases the GIL: threads run simulations on all cores in parallel.

Examples
--------
>>> import numpy as np
>>> from flatdesign.simulation.design import load_design
>>> config = load_design("default").controller_config()
>>> kernel = FastKernel(config)
>>> ref = np.zeros((100, 6)); ref[:, 2] = 0.1; ref[:, 0] = 0.1 * 0.01 * np.arange(100)
>>> out = kernel.run(ref, [0.0, 0.0, 0.0], config.params, initial_prolongation=[0.1])
>>> out.states.shape, bool(abs(out.states[-1, 0] - 0.1) < 1e-9)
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

    ``fd_closed_loop_step(state, x, ref, noise, disturbance, plant) ->
    (state_next, x_next, actuators, flags)`` where ``x`` is the true plant
    state at ``t_k``, ``noise`` (``n_x``) is added to it before the controller
    sees it, ``disturbance`` (``m``) is the command disturbance of Fig. 12 and
    ``plant`` the plant's true parameters (``FlatPlant.parameters``).

    Parameters
    ----------
    config : flatdesign.control.controller.ControllerConfig
    substeps : int
        RK4 steps per sample period (each of length ``Ts / substeps``); 4 is
        the accurate simulator's default.

    Examples
    --------
    >>> from flatdesign.simulation.design import load_design
    >>> f = closed_loop_step_function(load_design("default").controller_config())
    >>> f.name_out()
    ['state_next', 'x_next', 'actuators', 'flags']
    """
    from flatdesign.simulation.simulator import plant_step_function
    substeps = check_int("substeps", substeps)
    loop = config.inner
    step = config.step_function
    # The accurate simulator's own RK4 function: the same arithmetic, not a copy.
    rk4 = plant_step_function(config.model, config.sample_time, substeps)
    state = ca.SX.sym("state", config.state_size)
    x = ca.SX.sym("x", len(loop.plant_states))
    ref = ca.SX.sym("ref", loop.reference_size)
    noise = ca.SX.sym("noise", len(loop.plant_states))
    dist = ca.SX.sym("disturbance", loop.flat_dimension)
    plant = ca.SX.sym("plant", len(loop.parameters))
    # An invalid step already gives state_next = state (but for the plausibility counter) and zero
    # actuators/flags: the plant coasts one sample with stopped actuators, as with the C controller.
    state_next, act, flags, _, _ = step(state, x + noise, ref, dist)
    x_next = rk4(x, act, plant)
    # Common-subexpression elimination only shares identical nodes: same
    # operations, same rounding, fewer sin/cos calls in the generated C.
    outs = ca.cse([state_next, x_next, act, flags[0:2]])
    return ca.Function(_FUNC, [state, x, ref, noise, dist, plant], outs,
                       ["state", "x", "ref", "noise", "disturbance", "plant"],
                       ["state_next", "x_next", "actuators", "flags"])


# The time loop is deliberately tiny: everything model-specific is in the
# generated function, so this C never needs to change with the derivation.
_LOOP_C = r"""
#include <string.h>
#include <math.h>

/* Runs K samples. ref: K x NR, noise: K x NX or NULL, dist: K x NM or NULL,
   plant: NP, state: NS (in: initial, out: final), states: (K+1) x NX with
   row 0 set by the caller, act: K x NA or NULL, flags: K x 2 or NULL.
   Returns 0, or k+1 when the plant state became non-finite at sample k (the
   run stops there; later rows are left untouched). */
int fd_run(long K, const double* ref, const double* noise, const double* dist,
           const double* plant, double* state, double* states, double* act, double* flags) {
  const casadi_real* arg[FD_SZ_ARG + 1];
  casadi_real* res[FD_SZ_RES + 1];
  casadi_int iw[FD_SZ_IW + 1];
  casadi_real w[FD_SZ_W + 1];
  double state_next[FD_NS + 1], atmp[FD_NA + 1], ftmp[2];
  static const double zeros[FD_NX + FD_NM] = {0.0};
  long k;
  int i;
  for (k = 0; k < K; ++k) {
    double* x1 = states + FD_NX * (k + 1);
    arg[0] = state; arg[1] = states + FD_NX * k; arg[2] = ref + FD_NR * k;
    arg[3] = noise ? noise + FD_NX * k : zeros; arg[4] = dist ? dist + FD_NM * k : zeros; arg[5] = plant;
    res[0] = state_next; res[1] = x1;
    res[2] = act ? act + FD_NA * k : atmp; res[3] = flags ? flags + 2 * k : ftmp;
    if (FD_FUNC(arg, res, iw, w, 0)) return (int)(k + 1);
    memcpy(state, state_next, sizeof(double) * FD_NS);
    for (i = 0; i < FD_NX; ++i) if (!isfinite(x1[i])) return (int)(k + 1);
  }
  return 0;
}
"""


def kernel_source(config, substeps: int = 4) -> str:
    """C source of the closed-loop kernel (generated step + time loop).

    Examples
    --------
    >>> from flatdesign.simulation.design import load_design
    >>> "fd_run" in kernel_source(load_design("default").controller_config())
    True
    """
    f = closed_loop_step_function(config, substeps)
    gen = ca.CodeGenerator("fd_kernel.c", {"with_header": False, "casadi_real": "double",
                                           "casadi_int": "long long int"})
    gen.add(f)
    body = gen.dump()
    defines = (f"#define FD_SZ_ARG {f.sz_arg()}\n#define FD_SZ_RES {f.sz_res()}\n"
               f"#define FD_SZ_IW {f.sz_iw()}\n#define FD_SZ_W {f.sz_w()}\n"
               f"#define FD_NS {config.state_size}\n#define FD_FUNC {_FUNC}\n"
               f"#define FD_NX {len(config.inner.plant_states)}\n#define FD_NA {len(config.inner.actuators)}\n"
               f"#define FD_NM {config.inner.flat_dimension}\n#define FD_NR {config.inner.reference_size}\n")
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
    """One kernel run: ``states`` (K+1, n_x) at ``t_k``, ``actuators`` (K, n_act) and ``flags`` (K, 2).

    ``failed_at`` is the sample index where the plant state became non-finite
    (rows after it are NaN), or ``None``.
    """

    states: np.ndarray
    actuators: np.ndarray
    flags: np.ndarray
    final_state: np.ndarray
    failed_at: int | None

    @property
    def poses(self) -> np.ndarray:
        """The DDWMR's name for :attr:`states`."""
        return self.states

    @property
    def wheels(self) -> np.ndarray:
        """The DDWMR's name for :attr:`actuators`."""
        return self.actuators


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
    >>> from flatdesign.simulation.design import load_design
    >>> FastKernel(load_design("default").controller_config(), substeps=2).substeps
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

    def run(self, ref, x0, plant, initial_prolongation=None, noise=None, disturbance=None,
            initial_state=None, record_inputs=True) -> KernelOutput:
        """Simulate ``K = len(ref)`` samples; thread-safe, releases the GIL.

        Parameters
        ----------
        ref : array (K, (r + 1) m)
            The reference jet at ``t_k = k Ts`` (the controller's ``ref`` layout).
        x0 : array (n_x,)
            True initial plant state.
        plant : array
            The plant's true parameters (``FlatPlant.parameters``).
        initial_prolongation : array or float, optional
            Initial prolongation states (the DDWMR's speed ``u``).
        noise, disturbance : arrays (K, n_x), (K, m) or None
            Measurement noise on the state and command disturbance, per sample.
        initial_state : array or None
            Full controller state; overrides ``initial_prolongation``.
        record_inputs : bool
            Return actuators and flags (else they are not stored).
        """
        loop = self.config.inner
        n_x, n_a, m = len(loop.plant_states), len(loop.actuators), loop.flat_dimension
        ref = np.ascontiguousarray(ref, dtype=float)
        if ref.ndim != 2 or ref.shape[1] != loop.reference_size:
            raise ParameterError(f"ref: expected shape (K, {loop.reference_size}), got {ref.shape}")
        K = ref.shape[0]
        noise = _rows("noise", noise, n_x, K, optional=True)
        disturbance = _rows("disturbance", disturbance, m, K, optional=True)
        plant = np.ascontiguousarray(plant, dtype=float).reshape(-1)
        if plant.shape != (len(loop.parameters),) or not np.all(np.isfinite(plant)) or np.any(plant <= 0):
            raise ParameterError(f"plant: expected {len(loop.parameters)} positive finite parameters "
                                 f"({', '.join(self.config.model.parameter_keys)}), got {plant!r}")
        state = (self.config.initial_state(initial_prolongation) if initial_state is None
                 else np.array(initial_state, dtype=float).reshape(-1))
        if state.shape != (self.config.state_size,):
            raise ParameterError(f"initial_state: expected {self.config.state_size} values, got {state.shape}")
        state = np.ascontiguousarray(state)
        states = np.full((K + 1, n_x), np.nan)
        states[0] = np.asarray(x0, dtype=float).reshape(n_x)
        act = np.full((K, n_a), np.nan) if record_inputs else None
        flags = np.zeros((K, 2)) if record_inputs else None
        code = self._run(K, _ptr(ref), _ptr(noise), _ptr(disturbance), _ptr(plant), _ptr(state),
                         _ptr(states), _ptr(act), _ptr(flags))
        failed_at = int(code) - 1 if code else None
        return KernelOutput(states, act, flags, state, failed_at)
