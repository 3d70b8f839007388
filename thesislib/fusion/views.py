"""Virtual depth cameras on a sphere, depth maps rendered with Mitsuba 3, and the noise of Eq. (4.21).

Camera model (pinhole, OpenCV axes)
-----------------------------------
A :class:`Camera` maps a world point :math:`p` (metres) to camera coordinates
:math:`q = R p + t` (:math:`x` right, :math:`y` down, :math:`z` forward) and to the pixel

.. math:: u = f_x \\frac{q_x}{q_z} + c_x, \\qquad v = f_y \\frac{q_y}{q_z} + c_y,

where pixel ``[i, j]`` (row, column) has its centre at :math:`(u, v) = (j, i)`; the default
principal point :math:`(c_x, c_y) = ((W-1)/2, (H-1)/2)` is the image centre. The depth maps
hold the **z-depth** :math:`q_z` of the first surface hit through each pixel centre, in metres,
and **0 where the ray hits nothing** (background: the ray crosses free space only).

Defaults as the original OctNetFusion pipeline: :math:`640 \\times 480` pixels, :math:`f_x = f_y
= 351` (a horizontal field of view of 84.7 degrees). Cameras look at the origin from a sphere of
radius 4.5 m, which keeps the bounding sphere of every normalised shape (radius
:math:`\\le 2.27` m, :func:`thesislib.fusion.grid.normalize_mesh`) inside the vertical field of view.
The radius is not given in the thesis.

Rendering: Mitsuba 3's ``scalar_rgb`` variant (``llvm`` aborts on this machine, see
:mod:`thesislib.depth.render`), the ``aov`` integrator, one un-jittered sample per pixel centre.
The z-depth is computed from the ``position`` AOV as :math:`(R p + t)_z` and checked against the
``depth`` AOV (distance along the ray) on every render.

Thesis: §4.4.4.4, Fig. 4.29, Eq. (4.21)
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
import trimesh

__all__ = ["Camera", "look_at", "sphere_cameras", "input_view_indices", "render_depths",
           "add_depth_noise", "WIDTH", "HEIGHT", "FOCAL", "RADIUS", "N_GT_VIEWS"]

#: Image size and focal length of the original pipeline (pixels).
WIDTH, HEIGHT, FOCAL = 640, 480, 351.0

#: Distance of the cameras from the origin (metres); our choice (see the module docstring).
RADIUS = 4.5

#: Number of noise-free views for the ground truth (Thesis §4.4.4.4: "80 views cover all object surfaces").
N_GT_VIEWS = 80

VARIANT = "scalar_rgb"


@dataclass(frozen=True)
class Camera:
    """A pinhole camera: world-to-camera pose :math:`(R, t)` and intrinsics.

    .. math:: q = R p + t, \\qquad (u, v) = \\Bigl(f_x \\frac{q_x}{q_z} + c_x,\\; f_y \\frac{q_y}{q_z} + c_y\\Bigr)

    Parameters
    ----------
    rotation : ndarray (3, 3)
        :math:`R`, world to camera (rows are the camera axes in world coordinates).
    translation : ndarray (3,)
        :math:`t` (metres); the camera centre is :math:`-R^T t`.
    fx, fy, cx, cy : float
        Intrinsics in pixels (:math:`f_x, f_y > 0`).
    width, height : int
        :math:`W, H`.

    Raises
    ------
    ValueError
        If :math:`R` is not a rotation (the pose is not invertible as a rigid motion), a value is
        not finite, or an intrinsic is out of range.

    Thesis: §4.4.4.2 ("known extrinsic and intrinsic camera parameters")
    """

    rotation: np.ndarray
    translation: np.ndarray
    fx: float = FOCAL
    fy: float = FOCAL
    cx: float = (WIDTH - 1) / 2
    cy: float = (HEIGHT - 1) / 2
    width: int = WIDTH
    height: int = HEIGHT

    def __post_init__(self):
        r = np.asarray(self.rotation, dtype=np.float64)
        t = np.asarray(self.translation, dtype=np.float64)
        if r.shape != (3, 3) or not np.isfinite(r).all():
            raise ValueError(f"rotation: needs a finite 3x3 matrix, got shape {r.shape}")
        if abs(np.linalg.det(r) - 1) > 1e-6 or not np.allclose(r @ r.T, np.eye(3), atol=1e-6):
            raise ValueError("rotation: is not a rotation (R R^T = I, det R = 1); the camera pose "
                             f"must be an invertible rigid motion, got det {np.linalg.det(r):.6g}")
        if t.shape != (3,) or not np.isfinite(t).all():
            raise ValueError(f"translation: needs a finite vector (3,), got {t.tolist()}")
        for name in ("width", "height"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"{name}: needs a positive integer, got {v!r}")
        for name in ("fx", "fy"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(f"{name}: needs a finite focal length > 0, got {getattr(self, name)!r}")
        for name in ("cx", "cy"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name}: needs a finite principal point, got {getattr(self, name)!r}")
        object.__setattr__(self, "rotation", r)
        object.__setattr__(self, "translation", t)

    @property
    def center(self) -> np.ndarray:
        """Camera centre :math:`-R^T t` in world metres.

        Thesis: §4.4.4.4, Fig. 4.29 (views on a sphere)
        """
        return -self.rotation.T @ self.translation

    def project(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Pixel coordinates and z-depth of world points.

        .. math:: q = R p + t, \\quad u = f_x q_x / q_z + c_x, \\quad v = f_y q_y / q_z + c_y

        Parameters
        ----------
        points : Tensor, shape (N, 3)
            World points :math:`p` (x, y, z) in metres.

        Returns
        -------
        (u, v, z) : tuple of Tensors, shape (N,)
            Column, row (pixel centres at integers) and z-depth :math:`q_z`; ``u, v`` are only
            meaningful where ``z > 0``.

        Thesis: §4.4.4.2 ("projecting voxel v into the depth map")
        """
        r = torch.as_tensor(self.rotation, dtype=points.dtype)
        t = torch.as_tensor(self.translation, dtype=points.dtype)
        q = points @ r.T + t
        z = q[:, 2]
        safe = torch.where(z > 0, z, torch.ones_like(z))
        return self.fx * q[:, 0] / safe + self.cx, self.fy * q[:, 1] / safe + self.cy, z


def look_at(eye, target=(0.0, 0.0, 0.0), up=(0.0, 0.0, 1.0), **intrinsics) -> Camera:
    """A camera at ``eye`` looking at ``target`` with world ``up`` pointing up in the image.

    .. math:: z_c = \\frac{\\text{target} - \\text{eye}}{\\|\\cdot\\|}, \\quad
              x_c = \\frac{z_c \\times \\text{up}}{\\|\\cdot\\|}, \\quad y_c = z_c \\times x_c,
              \\quad R = [x_c, y_c, z_c]^T, \\quad t = -R\\,\\text{eye}

    (if ``up`` is parallel to the viewing direction, world :math:`y` is used instead).

    Parameters
    ----------
    eye, target, up : array-like (3,)
        World metres.
    **intrinsics
        ``fx, fy, cx, cy, width, height`` of :class:`Camera`.

    Returns
    -------
    Camera

    Raises
    ------
    ValueError
        If ``eye`` equals ``target`` or a vector is not finite (3,).

    Thesis: §4.4.4.4, Fig. 4.29 (cameras looking at the object)
    """
    vecs = []
    for name, v in (("eye", eye), ("target", target), ("up", up)):
        a = np.asarray(v, dtype=np.float64)
        if a.shape != (3,) or not np.isfinite(a).all():
            raise ValueError(f"{name}: needs a finite vector (3,), got {v!r}")
        vecs.append(a)
    e, tg, u = vecs
    z = tg - e
    if not np.linalg.norm(z) > 0:
        raise ValueError(f"eye: equals target {tg.tolist()}; the viewing direction is undefined")
    z /= np.linalg.norm(z)
    x = np.cross(z, u)
    if np.linalg.norm(x) < 1e-9 * max(np.linalg.norm(u), 1e-300):
        x = np.cross(z, [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    r = np.stack([x, y, z])
    return Camera(r, -r @ e, **intrinsics)


def sphere_cameras(n: int = N_GT_VIEWS, radius: float = RADIUS, **intrinsics) -> list[Camera]:
    """``n`` cameras equally spread on a sphere (Fibonacci lattice), all looking at the origin.

    .. math:: z_k = 1 - \\frac{2k + 1}{n}, \\quad \\varphi_k = k\\,\\pi(3 - \\sqrt 5), \\quad
              \\text{eye}_k = \\rho\\,\\bigl(\\sqrt{1 - z_k^2}\\cos\\varphi_k, \\sqrt{1 - z_k^2}
              \\sin\\varphi_k, z_k\\bigr)

    Parameters
    ----------
    n : int
        Number of views (the thesis: 80 for the ground truth).
    radius : float
        :math:`\\rho` in metres (> :math:`\\sqrt 3 \\cdot 1.5`, outside the cube).
    **intrinsics
        As :class:`Camera`.

    Returns
    -------
    list of Camera

    Raises
    ------
    ValueError
        If ``n < 1`` or ``radius`` does not put the cameras outside the cube.

    Thesis: §4.4.4.4, Fig. 4.29a ("equally spaced views sampled from a sphere")
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n: needs a positive integer number of views, got {n!r}")
    if not (isinstance(radius, (int, float, np.floating)) and radius > 1.5 * math.sqrt(3)):
        raise ValueError(f"radius: needs a distance > {1.5 * math.sqrt(3):.3f} m (outside the cube), "
                         f"got {radius!r}")
    golden = math.pi * (3.0 - math.sqrt(5.0))
    cams = []
    for k in range(int(n)):
        z = 1.0 - (2 * k + 1) / n
        rho = math.sqrt(max(0.0, 1.0 - z * z))
        eye = radius * np.array([rho * math.cos(k * golden), rho * math.sin(k * golden), z])
        cams.append(look_at(eye, **intrinsics))
    return cams


def input_view_indices(n_views: int, seed: int, n_total: int = N_GT_VIEWS) -> np.ndarray:
    """Which of the ``n_total`` ground-truth views are the ``n_views`` input views of a sample.

    .. math:: \\mathcal{C}_{\\text{in}} = \\{\\pi_1, \\dots, \\pi_N\\} \\subset \\mathcal{C}_{\\text{gt}}, \\quad
              \\pi = \\text{a seeded random permutation of } 1..80

    so the views of :math:`N` are among those of :math:`N + 1` (nested, as Table 4.4 needs).

    Parameters
    ----------
    n_views : int
        :math:`N` (the thesis: 1, 2, 4, 6).
    seed : int
        Seed of the draw (numpy ``default_rng``); the same seed gives the same views.
    n_total : int
        Views on the sphere (80).

    Returns
    -------
    ndarray of int64, shape (N,)
        Sorted indices into :func:`sphere_cameras` ``(n_total)``.

    Raises
    ------
    ValueError
        If ``n_views`` is not in ``[1, n_total]`` or ``seed`` is negative.

    Thesis: §4.4.4.4, Fig. 4.29b ("as input we use only a subset of these views")
    """
    for name, v in (("n_views", n_views), ("n_total", n_total), ("seed", seed)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
            raise ValueError(f"{name}: needs a non-negative integer, got {v!r}")
    if not 1 <= n_views <= n_total:
        raise ValueError(f"n_views: needs 1 <= n_views <= {n_total}, got {n_views}")
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 4421]))
    return np.sort(rng.permutation(int(n_total))[:int(n_views)]).astype(np.int64)


def _mi():
    import drjit as dr
    import mitsuba as mi

    if mi.variant() != VARIANT:
        mi.set_variant(VARIANT)
    dr.set_thread_count(1)
    return mi


def _mitsuba_mesh(mi, mesh: trimesh.Trimesh):
    v = np.ascontiguousarray(np.asarray(mesh.vertices, dtype=np.float32))
    f = np.ascontiguousarray(np.asarray(mesh.faces, dtype=np.uint32))
    m = mi.Mesh("shape", vertex_count=len(v), face_count=len(f), props=mi.Properties(),
                has_vertex_normals=False)
    params = mi.traverse(m)
    params["vertex_positions"] = type(params["vertex_positions"])(v.ravel())
    params["faces"] = type(params["faces"])(f.ravel())
    params.update()
    return m


def _sensor(mi, cam: Camera):
    if cam.fx != cam.fy or abs(cam.cx - (cam.width - 1) / 2) > 1e-9 or abs(cam.cy - (cam.height - 1) / 2) > 1e-9:
        raise ValueError("camera: rendering needs square pixels (fx == fy) and the principal point at the "
                         f"image centre ((W-1)/2, (H-1)/2), got fx={cam.fx}, fy={cam.fy}, cx={cam.cx}, cy={cam.cy}")
    fov = math.degrees(2.0 * math.atan(cam.width / (2.0 * cam.fx)))
    eye = cam.center
    z, y = cam.rotation[2], cam.rotation[1]
    t4 = mi.ScalarTransform4f().look_at(origin=[float(a) for a in eye],
                                        target=[float(a) for a in eye + z],
                                        up=[float(a) for a in -y])
    return mi.load_dict({"type": "perspective", "fov": fov, "fov_axis": "x", "near_clip": 1e-3,
                         "far_clip": 1e3, "to_world": t4,
                         "sampler": {"type": "stratified", "sample_count": 1, "jitter": False},
                         "film": {"type": "hdrfilm", "width": int(cam.width), "height": int(cam.height),
                                  "rfilter": {"type": "box"}, "pixel_format": "rgb"}})


def render_depths(mesh: trimesh.Trimesh, cameras, progress: bool = False) -> np.ndarray:
    """Noise-free z-depth maps of a triangle mesh seen by each camera (Mitsuba 3).

    .. math:: d^{(i)}[a, b] = \\bigl(R_i\\, p_{ab} + t_i\\bigr)_z, \\qquad p_{ab} =
              \\text{first hit of the ray through pixel centre } (b, a), \\quad 0 \\text{ if none}

    Parameters
    ----------
    mesh : trimesh.Trimesh
        In world metres (e.g. from :func:`thesislib.fusion.grid.normalize_mesh`); two-sided.
    cameras : Camera or sequence of Camera
        :math:`\\mathcal{C}`.
    progress : bool
        Show a tqdm bar over the views.

    Returns
    -------
    ndarray of float32, shape (V, H, W)
        z-depth in metres, 0 where the ray hits nothing.

    Raises
    ------
    TypeError
        If ``mesh`` is not a :class:`trimesh.Trimesh` or a camera is not a :class:`Camera`.
    ValueError
        If the mesh has no triangles or non-finite vertices, a camera has non-square pixels, or
        the cameras have different image sizes.
    RuntimeError
        If the z-depth from the position AOV disagrees with the depth AOV.

    Thesis: §4.4.4.4 (depth maps rendered from the 3D model), Fig. 4.29
    """
    if not isinstance(mesh, trimesh.Trimesh):
        raise TypeError(f"mesh: needs a trimesh.Trimesh, got {type(mesh).__name__}")
    if len(mesh.faces) == 0 or not np.isfinite(np.asarray(mesh.vertices)).all():
        raise ValueError("mesh: needs at least one triangle and finite vertices")
    cams = [cameras] if isinstance(cameras, Camera) else list(cameras)
    if not cams:
        raise ValueError("cameras: needs at least one camera")
    for c in cams:
        if not isinstance(c, Camera):
            raise TypeError(f"cameras: needs Camera objects, got {type(c).__name__}")
    if len({(c.width, c.height) for c in cams}) != 1:
        raise ValueError("cameras: all views need the same image size")
    mi = _mi()
    scene = mi.load_dict({"type": "scene", "shape": _mitsuba_mesh(mi, mesh)})
    aov = mi.load_dict({"type": "aov", "aovs": "dd:depth,pp:position"})
    out = np.zeros((len(cams), cams[0].height, cams[0].width), dtype=np.float32)
    it = cams
    if progress:
        from tqdm.auto import tqdm
        it = tqdm(cams, desc="render", leave=False)
    for k, cam in enumerate(it):
        a = np.array(mi.render(scene, sensor=_sensor(mi, cam), integrator=aov, spp=1), dtype=np.float64)
        t, p = a[..., 0], a[..., 1:4]
        hit = t > 0
        q = p @ cam.rotation.T + cam.translation
        z = np.where(hit, q[..., 2], 0.0)
        dist = np.linalg.norm(q, axis=-1)
        if hit.any() and np.abs(dist[hit] - (t[hit] + _near_offset(cam, hit))).max() > 1e-3 * (1 + dist[hit].max()):
            raise RuntimeError("render_depths: the position AOV disagrees with the depth AOV "
                               f"by {np.abs(dist[hit] - t[hit]).max():.3g} m")
        out[k] = z
    return out


def _near_offset(cam: Camera, hit: np.ndarray) -> np.ndarray:
    """Mitsuba's depth AOV starts at the near plane: distance of the ray start from the pinhole."""
    jj, ii = np.meshgrid(np.arange(cam.width), np.arange(cam.height))
    x = (jj - cam.cx) / cam.fx
    y = (ii - cam.cy) / cam.fy
    return (1e-3 * np.sqrt(1 + x * x + y * y))[hit]


def add_depth_noise(depth, sigma: float, seed: int) -> np.ndarray:
    """Depth-dependent Gaussian noise of Eq. (4.21).

    .. math:: d_n = d\\,\\bigl(1 + \\mathcal{N}(0, \\sigma^2)\\bigr)

    independently per pixel; pixels without a surface (:math:`d = 0`) stay 0.

    Parameters
    ----------
    depth : ndarray, shape (..., H, W)
        Noise-free z-depth :math:`d \\ge 0` (metres).
    sigma : float
        :math:`\\sigma \\ge 0` (the thesis: 0, 0.01, 0.02, 0.03).
    seed : int
        Seed of numpy's ``default_rng``; equal seeds give equal noise.

    Returns
    -------
    ndarray of float32, same shape

    Raises
    ------
    ValueError
        If ``depth`` has NaN, inf or negative values, or ``sigma`` is negative or not finite.

    Thesis: §4.4.4.4, Eq. (4.21)
    """
    d = np.asarray(depth, dtype=np.float64)
    if d.ndim < 2:
        raise ValueError(f"depth: needs shape (..., H, W), got {d.shape}")
    if not np.isfinite(d).all() or (d < 0).any():
        raise ValueError("depth: needs finite values >= 0 (0 = no surface), got NaN/inf or negative values")
    if not (isinstance(sigma, (int, float, np.floating)) and math.isfinite(sigma) and sigma >= 0):
        raise ValueError(f"sigma: needs a finite noise level >= 0, got {sigma!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed: needs a non-negative integer, got {seed!r}")
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 421]))
    noisy = d * (1.0 + sigma * rng.standard_normal(d.shape))
    return np.maximum(noisy, 0.0).astype(np.float32)
