"""Stage 5: the two-loop controller (inner loop from the derivation, linear outer loop, certification).

The entry points a user calls are importable from here, each loaded (with
SymPy or CasADi) on first use: ``from flatdesign.control import
pid_from_natural_frequency, certify``. The inner loop itself is
``flatdesign.control.inner_loop.inner_loop`` (its module has its name).
"""

from flatdesign.facade import lazy_names

_NAMES = {
    # the outer loop G (outer_loop.py, tf_expression.py)
    "pd_loop": "flatdesign.control.outer_loop:pd_loop",
    "pid_loop": "flatdesign.control.outer_loop:pid_loop",
    "pid_from_natural_frequency": "flatdesign.control.outer_loop:pid_from_natural_frequency",
    "chain_loop": "flatdesign.control.outer_loop:chain_loop",
    "pole_placement_loop": "flatdesign.control.outer_loop:pole_placement_loop",
    "make_outer_loop": "flatdesign.control.outer_loop:make_outer_loop",
    "discretize": "flatdesign.control.outer_loop:discretize",
    "parse_transfer_function": "flatdesign.control.tf_expression:parse_transfer_function",
    # certification (certification.py)
    "certify": "flatdesign.control.certification:certify",
    "certify_sampled": "flatdesign.control.certification:certify_sampled",
    "Certificate": "flatdesign.control.certification:Certificate",
    "SampledCertificate": "flatdesign.control.certification:SampledCertificate",
    # the sampled two-loop step (controller.py)
    "ControllerConfig": "flatdesign.control.controller:ControllerConfig",
    "controller_step_function": "flatdesign.control.controller:controller_step_function",
    "SampledController": "flatdesign.control.controller:SampledController",
}

__getattr__, __dir__, __all__ = lazy_names(__name__, _NAMES)
