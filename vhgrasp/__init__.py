"""vhgrasp: visuo-haptic grasping of unknown objects (Ottenhaus et al.) in Drake.

The algorithms live here as plain functions and classes; Drake LeafSystems
that wrap them live in the top-level `systems` package.
"""

__version__ = "0.1.0"
