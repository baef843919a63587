"""Monte Carlo robustness sweeps of the closed loop, fast and replayable: the entry points a user calls.

The package, one concept a module:

* :mod:`~flatdesign.simulation.sweep.spec` -- the spreads (what a sweep
  randomizes), all generated from the one table
  :data:`flatdesign.limits.SWEEP_SPREADS`: :class:`SweepSpec`, a design's
  ``[sweep]`` table (:class:`SweepSpreads`), the flags of ``flatdesign
  sweep`` and the kernel's job struct;
* :mod:`~flatdesign.simulation.sweep.sampling` -- what run ``k`` is: its
  draws (:func:`sample_run`), its design (:func:`run_design`), its replay in
  the accurate simulator (:func:`replay`), the kernel's job
  (:func:`batch_job`) and the fingerprint of everything that determines it;
* :mod:`~flatdesign.simulation.sweep.run` -- :func:`sweep`: plan,
  execute (threads or Dask, :mod:`~flatdesign.simulation.sweep.engine`)
  and collect the records (:class:`SweepResult`);
* :mod:`~flatdesign.simulation.sweep.records` -- the records, column by
  column in memory or a records file, and their statistics;
* :mod:`~flatdesign.simulation.sweep.parts` -- the part files of a chunked
  sweep: their schema, :func:`merge_chunks` and ``verify`` (the trust
  boundary).

Examples
--------
>>> from flatdesign.simulation.design import load_design
>>> from flatdesign.simulation.sweep import SweepSpec, sweep
>>> sweep(load_design("default"), runs=2, seed=1, spec=SweepSpec(duration=2.0), progress=False).summary()["runs"]
2
"""

from flatdesign.simulation.sweep.parts import VERIFY_RTOL, load_part, merge_chunks, verify_indices
from flatdesign.simulation.sweep.records import STAT_METRICS, summarize
from flatdesign.simulation.sweep.run import SweepResult, chunk_indices, parse_chunk, sweep
from flatdesign.simulation.sweep.sampling import (
    RunSample,
    batch_job,
    design_fingerprint,
    replay,
    run_design,
    run_seed_sequence,
    sample_run,
)
from flatdesign.simulation.sweep.spec import SweepSpec, SweepSpreads, check_spread

__all__ = ["SweepSpec", "SweepSpreads", "check_spread", "RunSample", "run_seed_sequence", "sample_run", "run_design",
           "replay", "batch_job", "design_fingerprint", "SweepResult", "sweep", "parse_chunk", "chunk_indices",
           "STAT_METRICS", "summarize", "merge_chunks", "load_part", "verify_indices", "VERIFY_RTOL"]
