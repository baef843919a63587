"""Compiled closed-loop simulation kernel for Monte Carlo sweeps.

One closed-loop sample is a single CasADi SX function composed from the
derived pieces (no formula is written here): the controller step of
:func:`flatdesign.control.controller.controller_step_function` on the
*measured* state ``x + noise``, then one sample of the actuated plant
(:func:`flatdesign.simulation.simulator.plant_step_function`: its exact
held-input flow, or RK4 substeps)
with the actuators held (zero-order hold) and the *plant's* parameters as an
input, so the plant may differ from the controller's model.

CasADi writes that function as C; two hand-written C loops (``kernel_c/*.c``) run it:

* ``fd_run`` -- one simulation over given inputs (:class:`FastKernel`);
* ``fd_batch`` -- a batch of sweep runs (:class:`BatchJob`), entirely in C:
  each run's random draws, with numpy's own algorithms (SeedSequence and
  PCG64 re-implemented bit for bit, numpy's distributions linked from its
  ``libnpyrandom.a``), so they are exactly those of
  :func:`flatdesign.simulation.sweeps.sampling.sample_run`,
  :meth:`~flatdesign.simulation.noise.MeasurementNoise.samples` and
  :meth:`~flatdesign.simulation.noise.Disturbance.samples`; the closed loop;
  and the metrics, streamed with the definitions of
  :func:`flatdesign.simulation.metrics.tracking_metrics`. Python does no
  work per run. The batch runs :func:`~flatdesign.simulation.lane_codegen.host_lanes`
  runs side by side, one per lane of a vector type: the step from
  :func:`~flatdesign.simulation.lane_codegen.lane_step_source` (CasADi's
  scalar C lane by lane for a step without a lane form), the metrics as
  vector operations, every lane's PCG64 in vector integer arithmetic and the
  ziggurat's first step inline (numpy's own function for the rest); every
  lane rounds as the scalar code, so the records do not depend on the lanes.

The library is compiled with the C runtime's flags
(:data:`flatdesign.compile_cache.MATCHING_CFLAGS`: ``-O2 -ffp-contract=off``, the same
roundings as CasADi's virtual machine) plus two that change no result
(:data:`KERNEL_CFLAGS`), through the package's compile cache
(:mod:`flatdesign.compile_cache`: keyed by content, ``$FLATDESIGN_CACHE_DIR``,
safe under concurrent builds), and called via ctypes, which releases the
GIL: threads run simulations on all cores in parallel.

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
import hashlib
import os
import threading
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from flatdesign.compile_cache import MATCHING_CFLAGS, build_shared_from_source, cache_dir, compiler_is_gcc
from flatdesign.control.actuator_ranges import ActuatorRanges
from flatdesign.errors import CompilerError, ParameterError
from flatdesign.simulation.lane_codegen import (
    LANES_ENV,
    host_lanes,
    lane_cflags,
    lane_prelude,
    lane_step_source,
    scalar_fmin_fmax,
)
from flatdesign.simulation.sweeps.spec import job_declaration, job_structure
from flatdesign.validation import check_int, check_substeps

if TYPE_CHECKING:  # CasADi loads lazily, when a kernel is built
    import casadi as ca

__all__ = ["FastKernel", "KernelOutput", "kernel_revision", "vm_fmin_fmax", "closed_loop_step_function", "kernel_source",
           "compile_library", "BatchJob", "BatchOutput", "batch_fields", "numpy_random_library", "KERNEL_CFLAGS"]

#: The kernel's flags: the C runtime's :data:`~flatdesign.compile_cache.MATCHING_CFLAGS`
#: (``-ffp-contract=off``: the same roundings as CasADi, hence as the simulator) plus two that
#: change no arithmetic. ``-fno-math-errno``: libm need not set ``errno`` (the same values);
#: ``-fno-thread-jumps``: GCC's jump threading duplicates the step's branches and so keeps
#: ``sin(a)`` and ``cos(a)`` apart; without it every pair becomes one ``sincos`` call (glibc's
#: ``sincos`` returns exactly ``sin`` and ``cos``), a fifth of the kernel's time. (A GCC flag: other
#: compilers, such as Clang, get the others only.)
KERNEL_CFLAGS = MATCHING_CFLAGS + ("-fno-math-errno", "-fno-thread-jumps")
_FUNC = "fd_closed_loop_step"
_LOCK = threading.Lock()
_LIBS: dict = {}
_DP = ctypes.POINTER(ctypes.c_double)


def closed_loop_step_function(config, substeps: int | None = None) -> ca.Function:
    """One sample of the closed loop as a CasADi function.

    ``fd_closed_loop_step(state, x, ref, noise, disturbance, plant) ->
    (state_next, x_next, actuators, flags)`` where ``flags`` is ``[saturated,
    singular]`` followed by each monitored quantity (``FlatPlant.limits``) at
    the true state, the controller's prolongation states before the step and
    the actuators, with the plant's parameters, as the simulator evaluates
    them (:attr:`~flatdesign.simulation.simulator.SimulationResult.monitored`); ``x`` is the true plant
    state at ``t_k``, ``noise`` (``n_x``) is added to it before the controller
    sees it, ``disturbance`` (``m``) is the command disturbance of Fig. 12 and
    ``plant`` the plant's true parameters (``FlatPlant.parameters``).

    Parameters
    ----------
    config : flatdesign.control.controller.ControllerConfig
    substeps : int or None
        How the plant is stepped (:func:`~flatdesign.simulation.simulator.plant_step_function`):
        None (the accurate simulator's default) for the plant's exact
        held-input flow when it has one, else 4 RK4 steps; an integer for
        that many RK4 steps of length ``Ts / substeps``.

    Examples
    --------
    >>> from flatdesign.simulation.design import load_design
    >>> f = closed_loop_step_function(load_design("default").controller_config())
    >>> f.name_out()
    ['state_next', 'x_next', 'actuators', 'flags']
    """
    import casadi as ca  # CasADi: only to build a kernel; a cached one runs without it

    from flatdesign.simulation.simulator import plant_step_function  # SymPy and CasADi: only to build a kernel
    substeps = check_substeps(substeps)
    loop = config.inner
    step = config.step_function
    # The accurate simulator's own plant step: the same arithmetic, not a copy.
    plant_step = plant_step_function(config.model, config.sample_time, substeps)
    state = ca.SX.sym("state", config.state_size)
    x = ca.SX.sym("x", len(loop.plant_states))
    ref = ca.SX.sym("ref", loop.reference_size)
    noise = ca.SX.sym("noise", len(loop.plant_states))
    dist = ca.SX.sym("disturbance", loop.flat_dimension)
    plant = ca.SX.sym("plant", len(loop.parameters))
    # An invalid step already gives state_next = state (but for the plausibility counter) and zero
    # actuators/flags: the plant coasts one sample with stopped actuators, as with the C controller.
    state_next, act, flags, _, _ = step(state, x + noise, ref, dist)
    x_next = plant_step(x, act, plant)
    monitored = loop.monitored_function(x, state[config.state_layout["zeta"]], act, plant)
    # Common-subexpression elimination only shares identical nodes: same
    # operations, same rounding, fewer sin/cos calls in the generated C.
    outs = ca.cse([state_next, x_next, act, ca.vertcat(flags[0:2], monitored)])
    return ca.Function(_FUNC, [state, x, ref, noise, dist, plant], outs,
                       ["state", "x", "ref", "noise", "disturbance", "plant"],
                       ["state_next", "x_next", "actuators", "flags"])


def _kernel_c(name: str) -> str:
    """One of the kernel's hand-written C parts (``kernel_c/``, shipped with the package)."""
    return (resources.files("flatdesign.simulation") / "kernel_c" / name).read_text(encoding="utf-8")


# The time loop is deliberately tiny: everything model-specific is in the
# generated function, so this C never needs to change with the derivation.
_LOOP_C = _kernel_c("run_loop.c")

_RANDOM_C = _kernel_c("random_draws.c")

# Needs lane_codegen.lane_prelude() before it (the vector types).
_LANE_RANDOM_C = _kernel_c("lane_random_draws.c")

_BATCH_C = _kernel_c("batch_loop.c")


def kernel_revision() -> str:
    """Short hash of the batch kernel's own C (its loops, draws and metrics; not the generated step).

    Part of a sweep's fingerprint: records computed by another revision of the
    kernel are not resumed or merged with this one's.

    Examples
    --------
    >>> len(kernel_revision())
    12
    """
    text = "\0".join([_LOOP_C, lane_prelude(), *scalar_fmin_fmax(), _RANDOM_C, _LANE_RANDOM_C, job_declaration(),
                      _BATCH_C])
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def vm_fmin_fmax(body: str) -> str:
    """CasADi's C ``body`` with its ``fmin``/``fmax`` choosing between two zeros as its virtual machine does.

    CasADi's C returns the C library's ``fmin(x, y)`` (glibc: the second of two
    zeros, the VM: the first); the kernel's scalar step takes
    :func:`~flatdesign.simulation.lane_codegen.scalar_fmin_fmax` instead, as its lanes.
    """
    fmin_body, fmax_body = scalar_fmin_fmax()
    return body.replace("return fmin(x, y);", fmin_body).replace("return fmax(x, y);", fmax_body)


def batch_fields(config) -> tuple:
    """``(name, width)`` of the per-run numbers ``fd_batch`` writes, in order (one source for C and Python).

    Examples
    --------
    >>> from flatdesign.simulation.design import load_design
    >>> dict(batch_fields(load_design("default").controller_config()))["plant"]
    2
    """
    loop = config.inner
    physical = [p for p in config.model.parameters if p.kind == "physical"]
    n_mon = len(loop.monitored_names)
    # the monitored limits' least and largest value and first time outside, only for a plant with some
    monitored = ((("monitored_min", n_mon), ("monitored_max", n_mon), ("monitored_first_violation_s", n_mon))
                 if n_mon else ())
    return (("initial_state", len(loop.plant_states)), ("plant", len(physical)), ("max_error_m", 1),
            ("max_error_per_channel_m", loop.flat_dimension), ("settling_time_s", 1),
            ("steady_state_mean_error_m", 1), ("peak_actuators", len(loop.actuators)),
            ("max_actuator_fraction", 1), ("saturated_fraction", 1), ("iae_m_s", 1), ("actuator_energy", 1)
            ) + monitored


def _structure(config) -> dict:
    """Index lists of the plant the batch draws depend on: flat output, angles, physical parameters."""
    plant = config.model.plant
    keys = list(config.model.parameter_keys)
    return {"flat": [plant.state.index(c) for c in plant.flat_output],
            "angles": [i for i, s in enumerate(plant.state) if s in set(plant.angles)],
            "physical": [keys.index(p.key) for p in config.model.parameters if p.kind == "physical"]}


def kernel_source(config, substeps: int | None = None) -> str:
    """C source of the closed-loop kernel (generated step + the two loops).

    Examples
    --------
    >>> from flatdesign.simulation.design import load_design
    >>> "fd_run" in kernel_source(load_design("default").controller_config())
    True
    """
    import casadi as ca  # CasADi: only to build a kernel; a cached one runs without it
    f = closed_loop_step_function(config, substeps)
    # static_aux: CasADi's scalar helpers (fabs, fmin, ...) get internal linkage, so they inline.
    gen = ca.CodeGenerator("fd_kernel.c", {"with_header": False, "casadi_real": "double",
                                           "casadi_int": "long long int", "static_aux": True})
    gen.add(f)
    body = vm_fmin_fmax(gen.dump())  # fmin/fmax of two zeros as CasADi's VM and the lanes
    structure = _structure(config)
    fields, offset = [], 0
    for name, width in batch_fields(config):
        fields.append(f"#define FD_O_{name.upper()} {offset}\n")
        offset += width
    m = config.inner.flat_dimension
    defines = (f"#define FD_SZ_ARG {f.sz_arg()}\n#define FD_SZ_RES {f.sz_res()}\n"
               f"#define FD_SZ_IW {f.sz_iw()}\n#define FD_SZ_W {f.sz_w()}\n"
               f"#define FD_NS {config.state_size}\n#define FD_FUNC {_FUNC}\n"
               f"#define FD_NX {len(config.inner.plant_states)}\n#define FD_NA {len(config.inner.actuators)}\n"
               f"#define FD_NM {m}\n#define FD_NR {config.inner.reference_size}\n"
               f"#define FD_NP {len(config.inner.parameters)}\n#define FD_NPC {min(m, 2)}\n"
               f"#define FD_NANG {len(structure['angles'])}\n#define FD_NPHYS {len(structure['physical'])}\n"
               f"#define FD_NU (2 + FD_NANG + FD_NPHYS)\n" + "".join(fields) + f"#define FD_NOUT {offset}\n"
               + _monitored_defines(config))
    # fd_batch steps FD_LANES runs side by side (lane_codegen: bit for bit as CasADi's C above).
    lane_step = lane_step_source(f, "fd_lane_step")
    lanes = lane_prelude() + (lane_step + "#define FD_LANE_STEP fd_lane_step\n" if lane_step else "")
    return body + "\n" + defines + _LOOP_C + lanes + _RANDOM_C + _LANE_RANDOM_C + job_declaration() + _BATCH_C


def _monitored_defines(config) -> str:
    """``FD_NMON``, ``FD_NFL`` and the monitored limits' ranges (design constants, as the step's own)."""
    loop = config.inner
    ranges = loop.monitored_ranges(config.params)
    n = 0 if ranges is None else ranges.size
    out = f"#define FD_NMON {n}\n#define FD_NFL (2 + FD_NMON)\n"
    if ranges is not None:
        out += ("static const double fd_mon_low[FD_NMON] = {" + ", ".join(repr(v) for v in ranges.low) + "};\n"
                "static const double fd_mon_high[FD_NMON] = {" + ", ".join(repr(v) for v in ranges.high) + "};\n")
    return out


def numpy_random_library() -> Path:
    """numpy's static library of its random distributions (``numpy/random/lib/libnpyrandom.a``).

    The kernel links it, so its normal variates and bounded integers come
    from numpy's own code; the archive's content is part of the cache key.
    """
    path = Path(np.__file__).resolve().parent / "random" / "lib" / "libnpyrandom.a"
    if not path.is_file():
        raise CompilerError(f"numpy: expected its C library of distributions at {path} (numpy >= 1.19 "
                            f"ships it), got no such file: reinstall numpy {np.__version__}")
    return path


def compile_library(source: str, compiler: str | None = None, numpy_random: bool = False,
                    lanes: int | None = None) -> Path:
    """Compile ``source`` into a shared library through the package's compile cache.

    ``numpy_random`` links numpy's distributions (:func:`numpy_random_library`)
    and compiles with :data:`KERNEL_CFLAGS` (the kernel) and the flags of
    ``lanes`` runs side by side (:func:`~flatdesign.simulation.lane_codegen.lane_cflags`;
    None: :func:`~flatdesign.simulation.lane_codegen.host_lanes`); otherwise with
    :data:`~flatdesign.compile_cache.MATCHING_CFLAGS`, the C runtime's flags.

    Examples
    --------
    >>> p = compile_library("int fd_answer(void) { return 42; }")
    >>> import ctypes; ctypes.CDLL(str(p)).fd_answer()
    42
    """
    if not numpy_random:
        return build_shared_from_source(source, "fd_kernel", cflags=MATCHING_CFLAGS, cc=compiler)
    chosen = lanes is not None or bool(os.environ.get(LANES_ENV))
    lanes = host_lanes() if lanes is None else lanes
    flags = KERNEL_CFLAGS if compiler_is_gcc(compiler) else tuple(f for f in KERNEL_CFLAGS if f != "-fno-thread-jumps")
    try:
        return build_shared_from_source(source, "fd_kernel", cflags=flags + lane_cflags(lanes), cc=compiler,
                                        libraries=(numpy_random_library(),))
    except CompilerError:
        if chosen or lanes <= 2:
            raise
    # The machine has wide vectors but the compiler cannot target them (e.g. GCC < 11 has no x86-64-v4):
    # two lanes, which every compiler builds, give the same records.
    return build_shared_from_source(source, "fd_kernel", cflags=flags + lane_cflags(2), cc=compiler,
                                    libraries=(numpy_random_library(),))


def load_kernel(source: str) -> ctypes.CDLL:
    """The kernel library of ``source``: compiled once (cache), loaded once per process, thread-safe."""

    # Keyed by the cache and the compiler too: a process that switches either builds (or finds) its own.
    key = (hashlib.sha256(source.encode()).hexdigest(), str(cache_dir()), os.environ.get("CC", ""), host_lanes())
    with _LOCK:
        lib = _LIBS.get(key)
        if lib is None:
            lib = ctypes.CDLL(str(compile_library(source, numpy_random=True)))
            lib.fd_run.restype = ctypes.c_int
            lib.fd_run.argtypes = [ctypes.c_long] + [_DP] * 8
            if lib.fd_init():
                raise CompilerError("kernel: expected numpy's normal variates to follow its ziggurat, got a "
                                    f"numpy {np.__version__} whose random_standard_normal does not")
            lib.fd_lanes.restype = ctypes.c_int
            lib.fd_lanes.argtypes = []
            lib.fd_batch.restype = ctypes.c_int
            lib.fd_batch.argtypes = [ctypes.c_void_p, ctypes.c_long, ctypes.c_long, _DP,
                                     ctypes.POINTER(ctypes.c_int64), _DP, ctypes.POINTER(ctypes.c_float),
                                     ctypes.c_long]
            _LIBS[key] = lib
    return lib


@dataclass(frozen=True, eq=False)
class KernelOutput:
    """One kernel run: ``states`` (K+1, n_x) at ``t_k``, ``actuators`` (K, n_act) and ``flags`` (K, 2).

    ``failed_at`` is the sample index where the plant state became non-finite
    (rows after it are NaN), or ``None``. ``monitored`` (K, k): the monitored
    quantities at each sample (:func:`closed_loop_step_function`), or None.
    """

    states: np.ndarray
    actuators: np.ndarray
    flags: np.ndarray
    final_state: np.ndarray
    failed_at: int | None
    monitored: np.ndarray | None = None


def _rows(name, value, width, K, optional=False):
    if value is None and optional:
        return None
    arr = np.ascontiguousarray(value, dtype=float)
    if arr.shape != (K, width):
        raise ParameterError(f"{name}: expected shape ({K}, {width}), got {arr.shape}")
    return arr



def _ptr(arr):
    return None if arr is None else arr.ctypes.data_as(_DP)


class FastKernel:
    """Compiled closed loop for one controller configuration.

    Parameters
    ----------
    config : flatdesign.control.controller.ControllerConfig
        Controller (its gains are compiled in as constants).
    substeps : int or None
        How model B is stepped per sample, as for :func:`closed_loop_step_function`
        (None, the simulator's default: the exact flow when the plant has one).

    Examples
    --------
    >>> from flatdesign.simulation.design import load_design
    >>> FastKernel(load_design("default").controller_config(), substeps=2).substeps
    2
    """

    def __init__(self, config, substeps: int | None = None):
        self.config = config
        self.substeps = check_substeps(substeps)
        self.source = kernel_source(config, self.substeps)
        lib = load_kernel(self.source)
        self.library_path = Path(lib._name)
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
            Initial prolongation states (e.g. a speed).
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
        n_mon = len(loop.monitored_names)
        flags = np.full((K, 2 + n_mon), np.nan) if record_inputs else None
        if flags is not None:
            flags[:, :2] = 0.0
        code = self._run(K, _ptr(ref), _ptr(noise), _ptr(disturbance), _ptr(plant), _ptr(state),
                         _ptr(states), _ptr(act), _ptr(flags))
        failed_at = int(code) - 1 if code else None
        if flags is None:
            return KernelOutput(states, act, flags, state, failed_at)
        return KernelOutput(states, act, flags[:, :2], state, failed_at, flags[:, 2:])


# --------------------------------------------------------------------------- batches of sweep runs

_LP = ctypes.POINTER(ctypes.c_long)


#: ``dist_mode`` of :class:`BatchJob`: a fixed table (constant, step, none), white or filtered Gaussian.
DIST_TABLE, DIST_WHITE, DIST_FILTERED = 0, 1, 2


@dataclass(frozen=True, eq=False)
class BatchOutput:
    """What :meth:`BatchJob.run` returns for ``count`` runs.

    ``values`` (count, n) float: the :func:`batch_fields` side by side;
    ``ints`` (count, 4) int64: run index, noise seed, disturbance seed, bits
    (1 diverged, 2 settled, 4 actuator limit respected); ``traces`` (count,
    ceil(K / stride), 1 + min(m, 2)) float32: ``|e|`` and the first two flat
    outputs every ``stride`` samples, or ``None``.
    """

    values: np.ndarray
    ints: np.ndarray
    traces: np.ndarray | None


class BatchJob:
    """Everything needed to run batches of one sweep: the kernel's C source and its numeric inputs.

    Picklable and small (the reference table is its largest part), so a
    cluster ships it to each worker once; a worker compiles the source once
    (:func:`load_kernel`, through its compile cache) and runs any batch of run
    indices. Built by :func:`flatdesign.simulation.sweeps.sampling.batch_job`;
    the parameters fill the C struct ``fd_job``, whose two sides (C and ctypes)
    :mod:`flatdesign.simulation.sweeps.spec` generates.

    Parameters
    ----------
    source : str
        :func:`kernel_source` of the design's controller.
    fields : tuple
        :func:`batch_fields` of that controller.
    seed : int
        The sweep's master seed.
    ref : array (K, (r + 1) m)
        The reference jet at every sample.
    sample_time, tolerance : float
        ``Ts`` and the settling tolerance (m).
    spreads : dict
        The spreads the kernel reads, by their field of ``fd_job``
        (:func:`~flatdesign.simulation.sweeps.spec.job_spreads`).
    x0, state0, plant0 : arrays
        Nominal plant state, initial controller state, nominal plant
        parameters.
    limits : ActuatorRanges
        The actuators' ranges.
    structure : dict
        ``flat``, ``angles``, ``physical`` index lists (:func:`_structure`).
    noise_std : array or None
        Measurement noise per state (``None``: no noise drawn).
    dist_mode : int
        :data:`DIST_TABLE`, :data:`DIST_WHITE` or :data:`DIST_FILTERED`.
    dist_std : array
        Disturbance standard deviation per channel.
    dist_table : array (K, m) or None
        The deterministic disturbance of :data:`DIST_TABLE` (``None``: zeros).
    dist_filter : tuple or None
        ``(b, a, L, sqrt(variance))`` of :data:`DIST_FILTERED`.
    """

    def __init__(self, source, fields, seed, ref, sample_time, tolerance, spreads, x0, state0, plant0, limits,
                 structure, noise_std, dist_mode, dist_std, dist_table=None, dist_filter=None):
        self.source = source
        self.fields = tuple(fields)
        self.seed = check_int("seed", seed, 0, 2**63 - 1)
        self.ref = np.ascontiguousarray(ref, dtype=float)
        self.samples = int(self.ref.shape[0])
        self.sample_time, self.tolerance = float(sample_time), float(tolerance)
        self.spreads = {str(k): float(v) for k, v in spreads.items()}
        vec = lambda v: np.ascontiguousarray(np.asarray(v, dtype=float).reshape(-1))  # noqa: E731
        self.x0, self.state0, self.plant0 = vec(x0), vec(state0), vec(plant0)
        self.limit_low, self.limit_high = vec(limits.low), vec(limits.high)
        self.structure = {k: np.ascontiguousarray(v, dtype=ctypes.c_long) for k, v in structure.items()}
        self.noise_std = None if noise_std is None else vec(noise_std)
        self.dist_mode = int(dist_mode)
        self.dist_std = vec(dist_std)
        self.dist_table = None if dist_table is None else np.ascontiguousarray(dist_table, dtype=float)
        self.dist_filter = dist_filter
        #: Workers check it: numpy's distributions must be the ones the client's replays use.
        self.numpy_version = np.__version__
        self.width = sum(w for _, w in self.fields)
        self._c = None

    @property
    def ranges(self) -> ActuatorRanges:
        """The actuators' ranges the kernel measures its runs against."""
        return ActuatorRanges(tuple(self.limit_low), tuple(self.limit_high))

    def __getstate__(self):
        state = dict(self.__dict__)
        state["_c"] = None  # pointers into this process's memory
        return state

    def _struct(self):
        if self._c is not None:
            return self._c
        if self.numpy_version != np.__version__:
            raise CompilerError(f"numpy: expected version {self.numpy_version} (the sweep's client) on this "
                                f"worker, got {np.__version__}: the random draws must be numpy's own")
        fd_job = job_structure()  # generated from the spreads' table, as the C declaration
        job = fd_job(samples=self.samples, sample_time=self.sample_time, tolerance=self.tolerance, seed=self.seed,
                     **self.spreads, x0=_ptr(self.x0), state0=_ptr(self.state0), plant0=_ptr(self.plant0),
                     flat=self.structure["flat"].ctypes.data_as(_LP),
                     angles=self.structure["angles"].ctypes.data_as(_LP),
                     physical=self.structure["physical"].ctypes.data_as(_LP),
                     noise_on=int(self.noise_std is not None),
                     noise_std=_ptr(self.noise_std) if self.noise_std is not None else None,
                     dist_mode=self.dist_mode, dist_std=_ptr(self.dist_std),
                     dist_table=_ptr(self.dist_table) if self.dist_table is not None else None,
                     limit_low=_ptr(self.limit_low), limit_high=_ptr(self.limit_high), ref=_ptr(self.ref))
        if self.dist_filter is not None:
            b, a, L, sd = self.dist_filter
            job.fb[:] = [float(v) for v in b]
            job.fa[:] = [float(v) for v in a]
            job.fl[:] = [float(v) for v in np.asarray(L, dtype=float).reshape(-1)]
            job.fsd = float(sd)
        lib = load_kernel(self.source)
        object.__setattr__(self, "_c", (job, lib))
        return self._c

    def run(self, start: int, count: int, trace_stride: int | None = None) -> BatchOutput:
        """Runs ``start .. start + count - 1``; thread-safe, releases the GIL.

        Examples
        --------
        >>> from flatdesign.simulation.design import load_design
        >>> from flatdesign.simulation.sweeps import SweepSpec, batch_job
        >>> job = batch_job(load_design("default"), 0, SweepSpec(duration=1.0))
        >>> out = job.run(3, 2)
        >>> out.ints[:, 0].tolist(), out.values.shape == (2, job.width)
        ([3, 4], True)
        """
        start = check_int("start", start, 0)
        count = check_int("count", count, 0)
        job, lib = self._struct()
        values = np.empty((count, self.width))
        ints = np.zeros((count, 4), dtype=np.int64)
        scratch = (np.empty(lib.fd_lanes() * self.samples * len(self.dist_std))
                   if self.dist_mode == DIST_FILTERED else None)
        traces = None
        stride = 0
        if trace_stride is not None:
            stride = check_int("trace_stride", trace_stride, 1)
            ntrace = -(-self.samples // stride)
            traces = np.zeros((count, ntrace, 1 + min(len(self.dist_std), 2)), dtype=np.float32)
        if count:
            code = lib.fd_batch(ctypes.byref(job), start, count, _ptr(values),
                                ints.ctypes.data_as(ctypes.POINTER(ctypes.c_int64)),
                                _ptr(scratch) if scratch is not None else None,
                                traces.ctypes.data_as(ctypes.POINTER(ctypes.c_float)) if traces is not None
                                else None, stride)
            if code:
                raise ParameterError(f"kernel: the closed-loop step failed in run {start + code - 1}")
        return BatchOutput(values, ints, traces)
