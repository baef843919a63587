"""flatdesign: flatness-based plant linearization and two-loop controller design.

The package turns a differentially flat plant (first: the differential-drive
wheeled mobile robot) into an equivalent trivial linear system, certifies a
linear outer loop for it, simulates the closed loop and exports embedded C.
"""

__version__ = "0.1.0"
