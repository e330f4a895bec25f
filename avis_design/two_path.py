"""Moved: seed 003's insertion-loss analysis lives next to its rig, in :mod:`derivations.two_path_analysis`.

This name remains an alias of that module (the same module object, private names and
monkeypatching included) for importers outside the rig that still use it
(:mod:`avis_design.sweep`'s ``L2`` quantity, its tests and benchmarks).  New code imports
:mod:`derivations.two_path_analysis`.
"""

import sys

from derivations import two_path_analysis as _moved

sys.modules[__name__] = _moved
