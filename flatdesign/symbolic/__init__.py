"""Stages 1-4: the plant description, the symbolic derivation, its proofs and the one road to CasADi.

The entry points a user calls are importable from here, each loaded (with
SymPy) on first use: ``from flatdesign.symbolic import FlatPlant, PlantModel,
derive_model``. The table below names the module each one lives in.
"""

from flatdesign.facade import lazy_names

_NAMES = {
    # the plant description (plant.py)
    "FlatPlant": "flatdesign.symbolic.plant:FlatPlant",
    "FlatChart": "flatdesign.symbolic.plant:FlatChart",
    "HeldInputFlow": "flatdesign.symbolic.plant:HeldInputFlow",
    "PlantModel": "flatdesign.symbolic.plant:PlantModel",
    "planar_arc_flow": "flatdesign.symbolic.plant:planar_arc_flow",
    # the derivation (derivation.py)
    "Derivation": "flatdesign.symbolic.derivation:Derivation",
    "derive": "flatdesign.symbolic.derivation:derive",
    "derive_model": "flatdesign.symbolic.derivation:derive_model",
    # its proofs (proofs.py)
    "verify": "flatdesign.symbolic.proofs:verify",
    "condition1": "flatdesign.symbolic.proofs:condition1",
    "condition2": "flatdesign.symbolic.proofs:condition2",
    "held_input_flow": "flatdesign.symbolic.proofs:held_input_flow",
    "flat_output_roundtrip": "flatdesign.symbolic.proofs:flat_output_roundtrip",
}

__getattr__, __dir__, __all__ = lazy_names(__name__, _NAMES)
