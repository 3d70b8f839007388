"""VolFus: volumetric TSDF fusion of Curless and Levoy with Newcombe's constant weights.

The baseline of Tables 4.2-4.8 and the ground truth of the fusion experiments (the thesis fuses 80
noise-free views, §4.4.4.4). The fusion itself is Eq. (4.20), implemented once in
:func:`thesislib.fusion.encodings.tsdf`; this module adds the grid-octree form and the
surface extraction.

Thesis: §4.4.4.2, Eq. (4.20); §4.4.4.4 (VolFus [45])
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
import trimesh

from thesislib.atomic import write_bytes
from thesislib.fusion import encodings as _enc
from thesislib.fusion import grid as _grid

__all__ = ["volfus", "volfus_octree", "extract_mesh", "write_mesh"]


def volfus(depths, cameras, resolution: int) -> torch.Tensor:
    """Fuse depth maps into a TSDF by averaging truncated signed distances (constant weights).

    .. math:: \\mathrm{tsdf}(v) = \\frac{\\sum_{i} [\\delta_v^{(i)} > -\\tau]\\,
              \\min(\\tau, \\max(-\\tau, \\delta_v^{(i)}))}{\\sum_{i} [\\delta_v^{(i)} > -\\tau]},
              \\qquad \\tau = 4 s

    Parameters
    ----------
    depths : ndarray or Tensor, shape (V, H, W)
        z-depth maps in metres (0 = no surface).
    cameras : sequence of Camera
        One per map.
    resolution : int
        :math:`R`.

    Returns
    -------
    Tensor float64, shape (R, R, R)
        TSDF in metres, positive in front of the surface, :math:`-\\tau` where unobserved.

    Raises
    ------
    ValueError
        As :func:`thesislib.fusion.encodings.check_depths`.

    Thesis: §4.4.4.2, Eq. (4.20) (Curless and Levoy [45], constant weights of Newcombe et al. [165])
    """
    return _enc.tsdf(depths, cameras, resolution)[0]


def volfus_octree(depths, cameras, resolution: int):
    """VolFus straight into a grid-octree (every non-constant cell split; exact).

    .. math:: O = \\texttt{from\\_dense}(\\mathrm{tsdf})

    Parameters
    ----------
    depths, cameras, resolution
        As :func:`volfus`.

    Returns
    -------
    thesislib.octree.fast.GridOctree
        Grid ``(1, R/8, R/8, R/8)``, one float32 channel (metres).

    Raises
    ------
    ValueError
        As :func:`volfus`.

    Thesis: §4.4.4.2, Eq. (4.20); §4.3.1.1, Eq. (4.7)
    """
    return _enc.encode_octree(depths, cameras, resolution, "tsdf")


def extract_mesh(tsdf, level: float = 0.0) -> trimesh.Trimesh:
    """Zero level set of a TSDF on the grid by marching cubes, in world metres.

    .. math:: \\mathcal{S} = \\{p : \\mathrm{tsdf}(p) = \\text{level}\\}, \\qquad
              p = \\bigl(-\\tfrac L2 + (w + \\tfrac12)s, -\\tfrac L2 + (h + \\tfrac12)s, -\\tfrac L2 + (d + \\tfrac12)s\\bigr)

    (``skimage.measure.marching_cubes`` on the ``[d, h, w]`` array; faces oriented with normals
    pointing out of the negative, occupied side).

    Parameters
    ----------
    tsdf : ndarray or Tensor, shape (R, R, R)
        TSDF in metres, indexed ``[d, h, w]``.
    level : float
        Iso-value (0 for the surface).

    Returns
    -------
    trimesh.Trimesh
        Empty (no faces) if the level set is empty.

    Raises
    ------
    ValueError
        If ``tsdf`` is not a cube of side :math:`R` (multiple of 8) or not finite.

    Thesis: §4.4.4.4, Fig. 4.30 (meshes of the fused TSDFs)
    """
    from skimage.measure import marching_cubes

    t = tsdf.detach().cpu().numpy() if isinstance(tsdf, torch.Tensor) else np.asarray(tsdf)
    t = t.astype(np.float64)
    if t.ndim != 3 or len(set(t.shape)) != 1:
        raise ValueError(f"tsdf: needs shape (R, R, R), got {t.shape}")
    r = _grid.check_resolution(t.shape[0], "tsdf side")
    if not np.isfinite(t).all():
        raise ValueError("tsdf: contains NaN or inf")
    if not (t.min() < level < t.max()):
        return trimesh.Trimesh(vertices=np.zeros((0, 3)), faces=np.zeros((0, 3), dtype=np.int64),
                               process=False)
    verts, faces, _, _ = marching_cubes(t, level=level)
    xyz = _grid.grid_to_world(verts[:, ::-1] + 0.5, r)
    # (d, h, w) -> (x, y, z) reverses the handedness: flip the faces so normals point outwards
    return trimesh.Trimesh(vertices=xyz, faces=faces[:, ::-1].copy(), process=False)


def write_mesh(mesh: trimesh.Trimesh, path) -> Path:
    """Write a mesh atomically (temporary file in the same folder, then ``os.replace``).

    .. math:: \\text{file} \\leftarrow \\mathcal{S} \\quad (\\text{all or nothing})

    Parameters
    ----------
    mesh : trimesh.Trimesh
    path : str or Path
        Target; the format follows the suffix (``.ply``, ``.obj``, ``.off``, ``.stl``).

    Returns
    -------
    Path

    Raises
    ------
    TypeError
        If ``mesh`` is not a :class:`trimesh.Trimesh`.
    ValueError
        If the suffix is not a mesh format trimesh writes.

    Thesis: §4.4.4.4, Fig. 4.30 (meshes of the fused TSDFs)
    """
    if not isinstance(mesh, trimesh.Trimesh):
        raise TypeError(f"mesh: needs a trimesh.Trimesh, got {type(mesh).__name__}")
    path = Path(path)
    fmt = path.suffix.lower().lstrip(".")
    if fmt not in ("ply", "obj", "off", "stl"):
        raise ValueError(f"path: needs a .ply, .obj, .off or .stl suffix, got {path.name!r}")
    data = mesh.export(file_type=fmt)
    write_bytes(path, data.encode() if isinstance(data, str) else data)
    return path
