"""The inverse reachability map of the planners: :mod:`drake_mm.irm`, under the name the
planners, the examples and users have always imported it by (the map moved to the foundation
when layer 1's shaped reward began to read it; ``optimization`` and ``rl`` import nothing of
each other)."""

from drake_mm.irm import (
    IRM_FORMAT,
    Irm,
    IrmCacheError,
    base_overlaps_table,
    build_irm,
    cache_dir,
    cache_path,
    grid_poses,
    irm_key,
    load_irm,
    load_or_build_irm,
    save_irm,
)

__all__ = [
    "IRM_FORMAT",
    "Irm",
    "IrmCacheError",
    "base_overlaps_table",
    "build_irm",
    "cache_dir",
    "cache_path",
    "grid_poses",
    "irm_key",
    "load_irm",
    "load_or_build_irm",
    "save_irm",
]
