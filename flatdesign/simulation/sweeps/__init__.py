"""Monte Carlo robustness sweeps of the closed loop, fast and replayable: the entry points a user calls.

The package, one concept a module, each importing only those above it:

* :mod:`~flatdesign.simulation.sweeps.spec` -- the spreads (what a sweep
  randomizes), all generated from the one table
  :data:`flatdesign.limits.SWEEP_SPREADS`: :class:`SweepSpec`, a design's
  ``[sweep]`` table (:class:`SweepSpreads`), the flags of ``flatdesign
  sweep`` and both sides of the kernel's job struct;
* :mod:`~flatdesign.simulation.sweeps.sampling` -- what run ``k`` is: its
  draws (:func:`sample_run`), its design (:func:`run_design`), its replay in
  the accurate simulator (:func:`replay`), the kernel's job
  (:func:`batch_job`) and the fingerprint of everything that determines it;
* :mod:`~flatdesign.simulation.sweeps.records` -- the records, column by
  column in memory or a records file, and their statistics;
* :mod:`~flatdesign.simulation.sweeps.engine` -- the batches on threads or
  a Dask cluster, and the check of what a worker sends back;
* :mod:`~flatdesign.simulation.sweeps.parts` -- the part files of a chunked
  sweep: their schema, :func:`merge_chunks` and ``verify`` (the trust
  boundary);
* :mod:`~flatdesign.simulation.sweeps.run` -- :func:`sweep`: plan,
  execute (local or Dask, through ``engine``) and collect the records
  (:class:`SweepResult`).

The names below are loaded when first used, so a module that needs only the
spreads (the design's loader, the kernel, ``flatdesign sweep --help``)
imports :mod:`~flatdesign.simulation.sweeps.spec` alone, not the
orchestrator.

Examples
--------
>>> from flatdesign.simulation.design import load_design
>>> from flatdesign.simulation.sweeps import SweepSpec, sweep
>>> sweep(load_design("default"), runs=2, seed=1, spec=SweepSpec(duration=2.0), progress=False).summary()["runs"]
2
"""

import importlib

#: The entry points, by the module that defines them (loaded on first use: PEP 562).
_EXPORTS = {
    "spec": ("SweepSpec", "SweepSpreads", "check_spread"),
    "sampling": ("RunSample", "run_seed_sequence", "sample_run", "run_design", "replay", "batch_job",
                 "design_fingerprint"),
    "run": ("SweepResult", "sweep", "parse_chunk", "chunk_indices"),
    "records": ("STAT_METRICS", "summarize"),
    "parts": ("merge_chunks", "load_part", "verify_indices", "VERIFY_RTOL"),
}
_HOME = {name: module for module, names in _EXPORTS.items() for name in names}

__all__ = list(_HOME)


def __getattr__(name):
    module = _HOME.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_HOME))
