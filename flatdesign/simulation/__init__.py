"""Stage 6: design files, references, simulation, metrics, sweeps and the minimum-time bound.

The entry points a user calls are importable from here, each loaded (with
NumPy, CasADi or SymPy) on first use: ``from flatdesign.simulation import
load_design, simulate, sweep, SweepSpec, bound, plan``. ``bound`` is
:func:`~flatdesign.simulation.min_time.minimum_time`, what ``flatdesign bound``
computes.
"""

from flatdesign.facade import lazy_names

_NAMES = {
    # designs (design.py, design_file.py)
    "Design": "flatdesign.simulation.design:Design",
    "load_design": "flatdesign.simulation.design:load_design",
    "read_design": "flatdesign.simulation.design:read_design",
    "design_from_dict": "flatdesign.simulation.design:design_from_dict",
    "dump_design": "flatdesign.simulation.design_file:dump_design",
    # references (references/)
    "reference_from_table": "flatdesign.simulation.references:reference_from_table",
    "FunctionReference": "flatdesign.simulation.references:FunctionReference",
    # one run (simulator.py, metrics.py, feasibility.py)
    "simulate": "flatdesign.simulation.simulator:simulate",
    "simulate_continuous": "flatdesign.simulation.simulator:simulate_continuous",
    "SimulationResult": "flatdesign.simulation.simulator:SimulationResult",
    "plant_step_function": "flatdesign.simulation.simulator:plant_step_function",
    "simulation_metrics": "flatdesign.simulation.metrics:simulation_metrics",
    "reference_feasibility": "flatdesign.simulation.feasibility:reference_feasibility",
    # sweeps (sweeps/, robustness.py, region.py)
    "sweep": "flatdesign.simulation.sweeps.run:sweep",
    "SweepSpec": "flatdesign.simulation.sweeps.spec:SweepSpec",
    "SweepResult": "flatdesign.simulation.sweeps.run:SweepResult",
    "replay": "flatdesign.simulation.sweeps.sampling:replay",
    "merge_chunks": "flatdesign.simulation.sweeps.parts:merge_chunks",
    "sensitivity_data": "flatdesign.simulation.robustness:sensitivity_data",
    "error_envelope_data": "flatdesign.simulation.robustness:error_envelope_data",
    "region_of_attraction": "flatdesign.simulation.region:region_of_attraction",
    # bound and plan (min_time.py, planning.py)
    "bound": "flatdesign.simulation.min_time:minimum_time",
    "minimum_time": "flatdesign.simulation.min_time:minimum_time",
    "plan": "flatdesign.simulation.planning:plan",
}

__getattr__, __dir__, __all__ = lazy_names(__name__, _NAMES)
