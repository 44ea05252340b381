"""The inverse reachability map of the planners: :mod:`drake_mm.irm`, under the name the
planners, the examples and users have always imported it by (the map moved to the foundation
when layer 1's shaped reward began to read it; ``optimization`` and ``rl`` import nothing of
each other)."""

from drake_mm.irm import *  # noqa: F403 (re-exported, every public name)
from drake_mm.irm import __all__  # noqa: F401
