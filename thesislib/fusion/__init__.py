"""Depth fusion of chapter 4 (Thesis §4.4.4): the 3 m voxel grid, virtual depth cameras,
the input encodings of Eq. (4.19)-(4.20), the VolFus and TV-L1 baselines, and the metrics of
Eq. (4.22)-(4.27).

Conventions (grid, indexing, truncation, TSDF sign and unit) are in :mod:`thesislib.fusion.grid`.

Thesis: §4.4.4
"""
from thesislib.fusion import grid
from thesislib.fusion.grid import (CUBE_SIDE, PADDING, TRUNCATION_VOXELS, check_resolution,
                                   grid_to_world, normalize_mesh, truncation, voxel_centers,
                                   voxel_size, world_to_grid, world_to_index)

__all__ = ["grid", "CUBE_SIDE", "PADDING", "TRUNCATION_VOXELS", "check_resolution",
           "grid_to_world", "normalize_mesh", "truncation", "voxel_centers", "voxel_size",
           "world_to_grid", "world_to_index"]
