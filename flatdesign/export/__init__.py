"""Stage 7: the C export of the controller and its host runtime.

The entry points a user calls are importable from here, each loaded on first
use: ``from flatdesign.export import export_c, CController, run_pil``.
"""

from flatdesign.facade import lazy_names

_NAMES = {
    "export_c": "flatdesign.export.c_export:export_c",
    "generate_c": "flatdesign.export.c_export:generate_c",
    "CController": "flatdesign.export.c_runtime:CController",
    "run_pil": "flatdesign.export.pil:run_pil",
}

__getattr__, __dir__, __all__ = lazy_names(__name__, _NAMES)
