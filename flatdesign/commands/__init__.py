"""Sub-commands of the ``flatdesign`` CLI, one module each (auto-discovered)."""
