"""One call per shape: render inputs and ground truth, fuse, score (Thesis §4.4.4.4).

Ground truth (the thesis's choice, kept): the TSDF of VolFus on :data:`~thesislib.fusion.views.N_GT_VIEWS`
= 80 **noise-free** views on a sphere ("80 views cover all object surfaces"). ModelNet meshes are
not watertight and their normals are not consistently oriented, so a signed distance computed
from the mesh would need a sign that the mesh does not define; fusing renders defines free space
by visibility, exactly as for the inputs. The 80 ground-truth views are rendered at half the
input resolution (:data:`GT_IMAGE_SCALE`: 320 x 240, :math:`f = 175.5`, the same field of view;
the pixel footprint at the object, about 25 mm, is below the 47 mm voxel at :math:`64^3`) to keep a
shape at about 10 s of rendering; the input views are rendered at 640 x 480. The input views are
:math:`N` of the 80 directions (:func:`~thesislib.fusion.views.input_view_indices`, nested in
:math:`N` for a seed), with the depth noise of Eq. (4.21).

Methods: ``"volfus"``, ``"tvl1"``, and ``"octnetfusion"``, which is looked up in
:mod:`thesislib.fusion.octnetfusion` (its function ``fuse(depths, cameras, resolution)``, returning
the TSDF in metres as a (R, R, R) tensor and loading the shipped weights); other code can add
methods with :func:`register_method`.

Thesis: §4.4.4.4, Eq. (4.21)-(4.24), Tables 4.2-4.8
"""
from __future__ import annotations

from typing import Callable

import numpy as np
import torch
import trimesh

from thesislib.fusion import grid as _grid
from thesislib.fusion import metrics as _metrics
from thesislib.fusion import views as _views
from thesislib.fusion.tvl1 import tvl1 as _tvl1
from thesislib.fusion.volfus import volfus as _volfus

__all__ = ["METHODS", "GT_IMAGE_SCALE", "register_method", "get_method", "gt_cameras",
           "input_cameras", "ground_truth", "noisy_inputs", "evaluate_mesh"]

#: Scale of the ground-truth renders relative to 640 x 480.
GT_IMAGE_SCALE = 0.5

#: Fusion methods: name -> ``fn(depths (V, H, W), cameras, resolution) -> TSDF (R, R, R) metres``.
METHODS: dict[str, Callable] = {"volfus": _volfus, "tvl1": _tvl1}


def register_method(name: str, fn: Callable) -> None:
    """Add a fusion method for :func:`evaluate_mesh` (e.g. a trained network).

    .. math:: \\text{fn}: (d^{(1..N)}, \\mathcal{C}, R) \\mapsto f \\in [-\\tau, \\tau]^{R \\times R \\times R}

    Parameters
    ----------
    name : str
        Method name.
    fn : callable
        ``fn(depths, cameras, resolution) -> Tensor (R, R, R)``, TSDF in metres.

    Raises
    ------
    TypeError
        If ``name`` is not a string or ``fn`` is not callable.

    Thesis: §4.4.4.4 (VolFus, TV-L1 and OctNetFusion compared on the same inputs)
    """
    if not isinstance(name, str) or not name:
        raise TypeError(f"name: needs a non-empty string, got {name!r}")
    if not callable(fn):
        raise TypeError(f"fn: needs a callable, got {type(fn).__name__}")
    METHODS[name] = fn


def get_method(name: str) -> Callable:
    """The fusion function of a method name (``"octnetfusion"`` from its module).

    .. math:: \\text{name} \\mapsto \\text{fn}

    Parameters
    ----------
    name : str
        ``"volfus"``, ``"tvl1"``, ``"octnetfusion"`` or a registered name.

    Returns
    -------
    callable

    Raises
    ------
    ValueError
        If the name is unknown.
    RuntimeError
        If ``"octnetfusion"`` is asked for before :mod:`thesislib.fusion.octnetfusion` provides
        ``fuse`` with its shipped weights.

    Thesis: §4.4.4.4 (the three methods of Tables 4.2-4.8)
    """
    if name in METHODS:
        return METHODS[name]
    if name == "octnetfusion":
        try:
            from thesislib.fusion import octnetfusion
        except ImportError as exc:
            raise RuntimeError("method 'octnetfusion': thesislib.fusion.octnetfusion is not available "
                               f"({exc}); the network and its shipped weights are the second half of "
                               "issue 13") from exc
        fn = getattr(octnetfusion, "fuse", None)
        if not callable(fn):
            raise RuntimeError("method 'octnetfusion': thesislib.fusion.octnetfusion has no "
                               "fuse(depths, cameras, resolution) yet (it loads the shipped weights)")
        return fn
    raise ValueError(f"method: needs one of {sorted(set(METHODS) | {'octnetfusion'})}, got {name!r}")


def gt_cameras(n: int = _views.N_GT_VIEWS, scale: float = GT_IMAGE_SCALE) -> list:
    """The ground-truth cameras: ``n`` views on the sphere at a reduced image size.

    .. math:: W' = sW, \\; H' = sH, \\; f' = s f

    Parameters
    ----------
    n : int
        Views (80).
    scale : float
        :math:`s \\in (0, 1]` with :math:`640 s, 480 s` integers.

    Returns
    -------
    list of Camera

    Raises
    ------
    ValueError
        If ``scale`` does not give an integer image size.

    Thesis: §4.4.4.4, Fig. 4.29a (80 views for the ground truth)
    """
    w, h = _views.WIDTH * scale, _views.HEIGHT * scale
    if not (0 < scale <= 1) or w != int(w) or h != int(h):
        raise ValueError(f"scale: needs 0 < scale <= 1 with 640*scale and 480*scale integers, got {scale!r}")
    w, h = int(w), int(h)
    return _views.sphere_cameras(n, fx=_views.FOCAL * scale, fy=_views.FOCAL * scale,
                                 cx=(w - 1) / 2, cy=(h - 1) / 2, width=w, height=h)


def input_cameras(n_views: int, seed: int) -> tuple[np.ndarray, list]:
    """The input cameras of a sample: ``n_views`` of the 80 directions at 640 x 480.

    .. math:: \\mathcal{C}_{\\text{in}} = \\{C_k : k \\in \\text{input\\_view\\_indices}(N, \\text{seed})\\}

    Parameters
    ----------
    n_views : int
        :math:`N`.
    seed : int
        Seed of the view draw.

    Returns
    -------
    (indices, cameras)

    Raises
    ------
    ValueError
        As :func:`thesislib.fusion.views.input_view_indices`.

    Thesis: §4.4.4.4, Fig. 4.29b
    """
    idx = _views.input_view_indices(n_views, seed)
    cams = _views.sphere_cameras(_views.N_GT_VIEWS)
    return idx, [cams[k] for k in idx]


def ground_truth(mesh_world: trimesh.Trimesh, resolutions, n_views: int = _views.N_GT_VIEWS,
                 scale: float = GT_IMAGE_SCALE) -> dict:
    """Ground-truth TSDFs: VolFus of noise-free renders from views all around the shape.

    .. math:: t = \\mathrm{tsdf}\\bigl(\\{d^{(i)}\\}_{i=1}^{80}\\bigr) \\quad \\text{(Eq. 4.20, no noise)}

    Parameters
    ----------
    mesh_world : trimesh.Trimesh
        Already in the cube (:func:`thesislib.fusion.grid.normalize_mesh`).
    resolutions : int or sequence of int
        :math:`R` values.
    n_views : int
        Views (80).
    scale : float
        Image scale of the renders (:data:`GT_IMAGE_SCALE`).

    Returns
    -------
    dict
        ``{R: Tensor (R, R, R) float64}`` TSDF in metres.

    Raises
    ------
    ValueError
        As :func:`thesislib.fusion.views.render_depths` and :func:`thesislib.fusion.volfus.volfus`.

    Thesis: §4.4.4.4, Fig. 4.29a
    """
    res = [resolutions] if isinstance(resolutions, (int, np.integer)) else list(resolutions)
    cams = gt_cameras(n_views, scale)
    depths = _views.render_depths(mesh_world, cams)
    return {int(r): _volfus(depths, cams, r) for r in res}


def noisy_inputs(clean, sigma: float, seed: int) -> np.ndarray:
    """The noisy input depth maps of Eq. (4.21) for a sample (noise seeded by ``seed``).

    .. math:: d_n = d\\,(1 + \\mathcal{N}(0, \\sigma^2))

    Parameters
    ----------
    clean : ndarray, shape (N, H, W)
        Noise-free renders of the input views.
    sigma : float
        :math:`\\sigma`.
    seed : int
        Noise seed.

    Returns
    -------
    ndarray float32, shape (N, H, W)

    Raises
    ------
    ValueError
        As :func:`thesislib.fusion.views.add_depth_noise`.

    Thesis: §4.4.4.4, Eq. (4.21)
    """
    return _views.add_depth_noise(clean, sigma, seed)


def evaluate_mesh(mesh: trimesh.Trimesh, method: str, resolution: int = 64, n_views: int = 4,
                  sigma: float = 0.02, seed: int = 0, *, rotation=None,
                  return_tsdf: bool = False) -> dict:
    """Fuse ``n_views`` noisy renders of a mesh with ``method`` and score it against the ground truth.

    .. math:: f = \\text{method}\\bigl(\\{d^{(i)}(1 + \\mathcal{N}(0, \\sigma^2))\\}_{i \\in \\mathcal{C}_{\\text{in}}}\\bigr),
              \\quad \\mathrm{MAE}(f, t),\\ \\mathrm{RMSE}(f, t)\\ [\\mathrm{mm}],\\ J(f, t)

    The mesh (any pose and scale) is normalised into the 3 m cube; the ground truth ``t`` fuses 80
    noise-free views (module docstring).

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Any pose and scale.
    method : {"volfus", "tvl1", "octnetfusion"} or a registered name
    resolution : int
        :math:`R` (multiple of 8).
    n_views : int
        :math:`N` input views (1 ... 80).
    sigma : float
        Noise level :math:`\\sigma \\ge 0` of Eq. (4.21).
    seed : int
        Seed of the view choice and of the noise.
    rotation : ndarray (3, 3), optional
        Applied to the mesh before normalisation.
    return_tsdf : bool
        Also return ``"tsdf"`` (the fused grid) and ``"gt"`` (the ground truth).

    Returns
    -------
    dict
        ``mae``, ``rmse`` (mm), ``iou`` (Jaccard, Eq. 4.24) and the settings.

    Raises
    ------
    ValueError
        If the method is unknown or an argument is invalid.
    RuntimeError
        For ``"octnetfusion"`` before its weights exist.
    TypeError
        If ``mesh`` is not a :class:`trimesh.Trimesh`.

    Thesis: §4.4.4.4, Eq. (4.21)-(4.24), Table 4.2
    """
    fn = get_method(method)
    r = _grid.check_resolution(resolution)
    if isinstance(sigma, bool) or not isinstance(sigma, (int, float, np.floating, np.integer)) \
            or not np.isfinite(sigma) or sigma < 0:
        raise ValueError(f"sigma: needs a finite noise level >= 0, got {sigma!r}")   # before any rendering
    world = _grid.normalize_mesh(mesh, rotation=rotation)
    idx, cams = input_cameras(n_views, seed)
    clean = _views.render_depths(world, cams)
    depths = noisy_inputs(clean, sigma, seed)
    t = ground_truth(world, r)[r]
    f = torch.as_tensor(fn(depths, cams, r), dtype=torch.float64)
    if tuple(f.shape) != (r, r, r):
        raise RuntimeError(f"method {method!r}: returned shape {tuple(f.shape)}, expected {(r, r, r)}")
    out = _metrics.fusion_metrics(f, t)
    out.update(method=method, resolution=r, n_views=int(n_views), sigma=float(sigma), seed=int(seed),
               views=[int(k) for k in idx])
    if return_tsdf:
        out.update(tsdf=f, gt=t)
    return out
