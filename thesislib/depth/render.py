"""Render synthetic depth super-resolution training data with Mitsuba 3 (§3.3.3, Fig. 3.4).

Per random scene (:func:`thesislib.depth.scenes.random_scene`) Mitsuba 3 (CPU variant
``scalar_rgb``; the ``llvm_ad_rgb`` JIT variant aborts in LLVM's instruction selection on the
path tracer on this machine) renders

* a **depth map** with the ``aov`` integrator (``depth`` AOV), one sample per pixel at the
  **pixel centre** (``stratified`` sampler, ``sample_count=1``, ``jitter=False``; box filter),
  so pixel :math:`(i, j)` holds the depth of the ray through :math:`(j + 1/2, i + 1/2)`:
  pixel-aligned, no averaging across depth edges;
* an **intensity image** (the guidance image :math:`g` of §3.3.3) with the ``path`` integrator.

Depth convention
----------------
Mitsuba's ``depth`` AOV is the ray parameter :math:`t` of the hit, measured from the ray's
origin on the **near plane** (the perspective camera starts its rays at
:math:`t_0 = n / \\cos\\theta`, :math:`n` = ``near_clip``), along the unit ray direction. We store
the **z-depth** (distance to the image plane along the optical axis)

.. math:: Z = t \\cos\\theta + n, \\qquad
          \\cos\\theta = \\Bigl(1 + \\tfrac{(j + 1/2 - W/2)^2 + (i + 1/2 - H/2)^2}{f^2}\\Bigr)^{-1/2},

with :math:`f = (W/2) / \\tan(\\varphi_x/2)`; it is checked against the ``position`` AOV
(camera at the origin looking along :math:`+z`, so :math:`Z = p_z`) on every render.

Disparity
---------
:math:`d = f B / Z` (Eq. 3.1 with the thesis's rectified stereo pair) in the units of
**full-size Middlebury disparities**, so that the benchmark noise model (additive Gaussian,
:math:`\\sigma = c/d`) applies unchanged. The baseline :math:`B` is chosen per scene from the
rendered depth range :math:`[Z_\\min, Z_\\max]` and the scene's uniform number
:math:`u` (``baseline_u``):

.. math:: d_\\text{far} = 70 + u\\,(220\\,Z_\\min/Z_\\max - 70), \\qquad B = d_\\text{far} Z_\\max / f,

so that :math:`70 \\le d \\le 220` on every pixel.

Data contract (read by the training code; do not change)
--------------------------------------------------------
Sample :math:`i` of a split is ``<out>/<split>/<i:05d>.npz`` holding

========== ============== =====================================================
name       dtype, shape   content
========== ============== =====================================================
disparity  float32 (H, W) full-size disparity in pixels, > 0 everywhere
depth      float32 (H, W) z-depth :math:`Z` in scene units
intensity  float32 (H, W) rendered luminance, tone mapped to [0, 1]
valid      bool (H, W)    pixels whose ray hit a surface (all, by construction)
meta       str (0-d)      JSON: seed, split, index, generator version, the scene
                          description, focal length ``focal`` (px), ``baseline``,
                          ``near_clip``, ``variant``, ``mitsuba_version``, ``spp``
========== ============== =====================================================

Sample :math:`i` depends only on ``(seed, split, i)`` (numpy ``SeedSequence([seed, split_id,
i])``; ``train`` and ``val`` have different ``split_id`` and so disjoint streams); files are
written atomically with fixed zip timestamps, so a resumed run is bit-identical to an
uninterrupted one. :func:`load_sample` and :func:`list_samples` read them.

CLI::

    python -m thesislib.depth.render --n 750 --size 622 810 --split train --seed 0 --out DIR

Thesis: §3.3.3 (Mitsuba renders an intensity and a depth map per random scene), Fig. 3.4,
§3.4 (750 training maps of 622 × 810, 25 validation maps).
"""
from __future__ import annotations

import argparse
import io
import json
import math
import os
import sys
import zipfile
from pathlib import Path

import numpy as np

from thesislib.atomic import atomic_path
from thesislib.depth.scenes import (GENERATOR_VERSIONS, focal_length, mesh_arrays,
                                    random_scene, texture_image)

SPLITS = ("train", "val")
VARIANT = "scalar_rgb"
#: Benchmark disparity range (full-size Middlebury pixels) the depth is mapped onto.
DISPARITY_RANGE = (70.0, 220.0)
_ARRAYS = ("disparity", "depth", "intensity", "valid")


def default_out() -> Path:
    """The render cache: ``$THESISLIB_CACHE/renders`` or ``~/.cache/thesislib/renders``.

    .. math:: \\texttt{out} = \\texttt{cache}/\\texttt{renders}

    Returns
    -------
    pathlib.Path

    Thesis: §3.3.3 (the rendered training set lives outside git)
    """
    base = os.environ.get("THESISLIB_CACHE") or os.path.join(os.path.expanduser("~"), ".cache",
                                                            "thesislib")
    return Path(base) / "renders"


def _mi(threads: int | None = None):
    import drjit as dr
    import mitsuba as mi

    if mi.variant() != VARIANT:
        mi.set_variant(VARIANT)
    if threads is not None:
        dr.set_thread_count(int(threads))
    return mi


def sample_rng(seed: int, split: str, index: int) -> np.random.Generator:
    """The random generator of sample ``index`` of ``split``: a function of the triple only.

    .. math:: \\text{rng}_{s,\\ell,i} = \\text{PCG64}(\\text{SeedSequence}([s, \\ell, i]))

    Parameters
    ----------
    seed : int
        Base seed :math:`s \\ge 0`.
    split : {"train", "val"}
        Split :math:`\\ell` (its position in :data:`SPLITS`).
    index : int
        Sample index :math:`i \\ge 0`.

    Returns
    -------
    numpy.random.Generator

    Raises
    ------
    ValueError
        If ``split`` is unknown or ``seed``/``index`` is negative.

    Thesis: §3.3.3 (reproducible random scenes)
    """
    _check_split(split, "sample_rng")
    for name, v in (("seed", seed), ("index", index)):
        if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 0:
            raise ValueError(f"sample_rng: {name} must be a non-negative integer, got {v!r}")
    return np.random.default_rng(np.random.SeedSequence([int(seed), SPLITS.index(split),
                                                         int(index)]))


def _check_split(split: str, func: str) -> None:
    if split not in SPLITS:
        raise ValueError(f"{func}: split must be one of {SPLITS}, got {split!r}")


def ray_cosines(height: int, width: int, focal: float) -> np.ndarray:
    """Cosine between the pinhole ray through each pixel centre and the optical axis.

    .. math:: \\cos\\theta_{ij} = \\Bigl(1 + \\frac{(j + \\tfrac12 - \\tfrac W2)^2
              + (i + \\tfrac12 - \\tfrac H2)^2}{f^2}\\Bigr)^{-1/2}

    Parameters
    ----------
    height, width : int
        :math:`H, W`.
    focal : float
        :math:`f > 0` in pixels.

    Returns
    -------
    ndarray, shape (H, W), float64

    Raises
    ------
    ValueError
        If a size is not positive or ``focal`` is not > 0.

    Thesis: §3.3.3 (pinhole camera of the renderer)
    """
    for name, v in (("height", height), ("width", width)):
        if int(v) != v or v < 1:
            raise ValueError(f"ray_cosines: {name} must be a positive integer, got {v!r}")
    if not focal > 0:
        raise ValueError(f"ray_cosines: focal must be > 0, got {focal!r}")
    y = (np.arange(height) + 0.5 - height / 2) / focal
    x = (np.arange(width) + 0.5 - width / 2) / focal
    return 1.0 / np.sqrt(1.0 + x[None, :] ** 2 + y[:, None] ** 2)


def ray_distance_to_zdepth(t: np.ndarray, focal: float, near_clip: float = 0.0) -> np.ndarray:
    """z-depth from Mitsuba's ``depth`` AOV (ray parameter measured from the near plane).

    .. math:: Z_{ij} = t_{ij} \\cos\\theta_{ij} + n

    Parameters
    ----------
    t : ndarray, shape (H, W)
        Ray parameter :math:`t` of the first hit (unit direction), from the near plane.
    focal : float
        :math:`f > 0` in pixels.
    near_clip : float
        :math:`n \\ge 0`, the camera's ``near_clip`` (0 for a ray distance from the pinhole).

    Returns
    -------
    ndarray, shape (H, W), float64

    Raises
    ------
    ValueError
        If ``t`` is not 2-D or ``near_clip`` < 0.

    Thesis: §3.3.3 (the depth map of the renderer as z-depth)
    """
    t = np.asarray(t, np.float64)
    if t.ndim != 2:
        raise ValueError(f"ray_distance_to_zdepth: t must be 2-D (H, W), got shape {t.shape}")
    if not near_clip >= 0:
        raise ValueError(f"ray_distance_to_zdepth: near_clip must be >= 0, got {near_clip!r}")
    return t * ray_cosines(t.shape[0], t.shape[1], focal) + near_clip


def depth_to_disparity(depth: np.ndarray, focal: float, baseline: float) -> np.ndarray:
    """Disparity of a rectified stereo pair from z-depth (the inverse of triangulation).

    .. math:: d(p) = \\frac{f B}{Z(p)}

    Parameters
    ----------
    depth : ndarray, shape (H, W)
        :math:`Z > 0`.
    focal : float
        :math:`f > 0` in pixels.
    baseline : float
        :math:`B > 0` in the units of :math:`Z`.

    Returns
    -------
    ndarray, shape (H, W), float64
        :math:`d` in pixels.

    Raises
    ------
    ValueError
        If ``focal``/``baseline`` is not > 0 or a depth is not finite and > 0.

    Thesis: §3.1 (depth from disparity, Eq. 3.1), §3.3.3
    """
    z = np.asarray(depth, np.float64)
    if not focal > 0:
        raise ValueError(f"depth_to_disparity: focal must be > 0, got {focal!r}")
    if not baseline > 0:
        raise ValueError(f"depth_to_disparity: baseline must be > 0, got {baseline!r}")
    if not np.all(np.isfinite(z) & (z > 0)):
        raise ValueError("depth_to_disparity: depth must be finite and > 0 everywhere")
    return focal * baseline / z


def choose_baseline(z_min: float, z_max: float, focal: float, u: float,
                    d_range: tuple[float, float] = DISPARITY_RANGE) -> float:
    """Baseline that maps the depth range into the benchmark's disparity range.

    .. math:: d_\\text{far} = d_\\text{lo} + u\\,(d_\\text{hi} Z_\\min / Z_\\max - d_\\text{lo}),
              \\qquad B = d_\\text{far} Z_\\max / f

    so that :math:`d = fB/Z \\in [d_\\text{far}, d_\\text{far} Z_\\max / Z_\\min]
    \\subseteq [d_\\text{lo}, d_\\text{hi}]`.

    Parameters
    ----------
    z_min, z_max : float
        :math:`0 < Z_\\min \\le Z_\\max`.
    focal : float
        :math:`f > 0`.
    u : float
        :math:`u \\in [0, 1]`.
    d_range : (float, float)
        :math:`(d_\\text{lo}, d_\\text{hi})`, default (70, 220) full-size pixels.

    Returns
    -------
    float
        :math:`B`.

    Raises
    ------
    ValueError
        If the depth ratio :math:`Z_\\max/Z_\\min` exceeds :math:`d_\\text{hi}/d_\\text{lo}`
        or an argument is out of range.

    Thesis: §3.3.3, §3.4.5 (benchmark disparities, noise :math:`\\sigma = c/d`)
    """
    lo, hi = d_range
    if not 0 < lo < hi:
        raise ValueError(f"choose_baseline: d_range must be 0 < lo < hi, got {d_range!r}")
    if not 0 < z_min <= z_max:
        raise ValueError(f"choose_baseline: need 0 < z_min <= z_max, got {z_min!r}, {z_max!r}")
    if not 0 <= u <= 1:
        raise ValueError(f"choose_baseline: u must be in [0, 1], got {u!r}")
    if not focal > 0:
        raise ValueError(f"choose_baseline: focal must be > 0, got {focal!r}")
    top = hi * z_min / z_max
    if top < lo:
        raise ValueError(f"choose_baseline: depth ratio z_max/z_min = {z_max / z_min:.3f} exceeds "
                         f"the disparity ratio {hi / lo:.3f}")
    return (lo + u * (top - lo)) * z_max / focal


# ----------------------------------------------------------------------------- Mitsuba scene
def _rotation_matrix(axis_angle: list[float]) -> np.ndarray:
    ax = np.asarray(axis_angle[:3], np.float64)
    ax = ax / np.linalg.norm(ax)
    a = math.radians(axis_angle[3])
    k = np.array([[0, -ax[2], ax[1]], [ax[2], 0, -ax[0]], [-ax[1], ax[0], 0]])
    return np.eye(3) + math.sin(a) * k + (1 - math.cos(a)) * (k @ k)


def _bsdf(mi, material: dict) -> dict:
    img = texture_image(material["texture"])
    tint = np.asarray(material["tint"], np.float32) * np.float32(material["albedo"])
    tiles = material["tiles"]
    return {"type": "twosided",
            "material": {"type": "diffuse",
                         "reflectance": {"type": "bitmap", "raw": True,
                                         "bitmap": mi.Bitmap(np.ascontiguousarray(img * tint)),
                                         "to_uv": mi.ScalarTransform3f().scale([tiles, tiles])}}}


def _mesh(mi, name: str, obj: dict, bsdf: dict):
    v, f, uv = mesh_arrays(obj["mesh"])
    r = _rotation_matrix(obj["rotation"])
    pos = (v.astype(np.float64) * obj["scale"]) @ r.T + np.asarray(obj["center"])
    props = mi.Properties()
    props["bsdf"] = mi.load_dict(bsdf)
    mesh = mi.Mesh(name, vertex_count=len(v), face_count=len(f), props=props,
                   has_vertex_normals=False, has_vertex_texcoords=True)
    params = mi.traverse(mesh)
    for key, arr in (("vertex_positions", pos.astype(np.float32)), ("faces", f),
                     ("vertex_texcoords", uv)):
        params[key] = type(params[key])(np.ascontiguousarray(arr).ravel())
    params.update()
    return mesh


def _shapes(mi, obj: dict, k: int) -> dict:
    T = mi.ScalarTransform4f
    kind, c = obj["kind"], obj["center"]
    bsdf = _bsdf(mi, obj["material"])
    rot = T().translate(c).rotate(obj["rotation"][:3], obj["rotation"][3])
    if kind == "cube":
        return {f"o{k}": {"type": "cube", "to_world": rot.scale(obj["half_extents"]), "bsdf": bsdf}}
    if kind == "sphere":
        return {f"o{k}": {"type": "sphere", "to_world": rot.scale(obj["radius"]), "bsdf": bsdf}}
    if kind == "plane":
        hx, hy = obj["half_extents"]
        return {f"o{k}": {"type": "rectangle", "to_world": rot.scale([hx, hy, 1.0]),
                          "bsdf": bsdf}}
    if kind == "cylinder":
        axis = _rotation_matrix(obj["rotation"])[:, 2]
        rad, half = obj["radius"], obj["length"] / 2
        p0 = [float(v) for v in np.asarray(c) - half * axis]
        p1 = [float(v) for v in np.asarray(c) + half * axis]
        out = {f"o{k}": {"type": "cylinder", "p0": p0, "p1": p1, "radius": rad, "bsdf": bsdf}}
        for cap, p in (("a", p0), ("b", p1)):  # close the tube with two disks
            out[f"o{k}{cap}"] = {"type": "disk", "bsdf": bsdf, "to_world": T().translate(p).rotate(
                obj["rotation"][:3], obj["rotation"][3]).scale([rad, rad, 1.0])}
        return out
    if kind == "mesh":
        return {f"o{k}": _mesh(mi, f"o{k}", obj, bsdf)}
    raise ValueError(f"scene object {k}: unknown kind {kind!r}")


def mitsuba_scene(desc: dict, height: int, width: int, spp: int):
    """Instantiate a scene description as a Mitsuba 3 scene with two sensors.

    Sensor 0 (depth): pinhole, ``stratified`` sampler with one un-jittered sample per pixel
    (pixel centres), box filter. Sensor 1 (intensity): same camera, ``independent`` sampler
    with ``spp`` samples, box filter.

    .. math:: f = \\frac{W/2}{\\tan(\\varphi_x/2)}

    Parameters
    ----------
    desc : dict
        From :func:`thesislib.depth.scenes.random_scene`.
    height, width : int
        :math:`H, W`.
    spp : int
        Samples per pixel of the intensity image.

    Returns
    -------
    mitsuba.Scene

    Thesis: §3.3.3 ("a scene is defined by placing objects, light sources, and sensors")
    """
    mi = _mi()
    T = mi.ScalarTransform4f
    cam = desc["camera"]

    def sensor(sampler):
        return {"type": "perspective", "fov": cam["fov_x_deg"], "fov_axis": "x",
                "near_clip": cam["near_clip"], "far_clip": 1e4,
                "to_world": T().look_at(origin=[0, 0, 0], target=[0, 0, 1], up=[0, 1, 0]),
                "sampler": sampler,
                "film": {"type": "hdrfilm", "width": width, "height": height,
                         "rfilter": {"type": "box"}, "pixel_format": "rgb"}}

    wall = desc["wall"]
    d = {"type": "scene",
         "s_depth": sensor({"type": "stratified", "sample_count": 1, "jitter": False}),
         "s_image": sensor({"type": "independent", "sample_count": spp}),
         "wall": {"type": "rectangle", "bsdf": _bsdf(mi, wall["material"]),
                  "to_world": T().translate([0, 0, wall["z"]]).rotate([1, 0, 0], wall["tilt_x"])
                  .rotate([0, 1, 0], wall["tilt_y"]).scale(30.0)},
         "light": {"type": "point", "position": desc["light"]["position"],
                   "intensity": {"type": "rgb", "value": desc["light"]["intensity"]}},
         "ambient": {"type": "constant", "radiance": {"type": "rgb", "value": desc["ambient"]}}}
    for k, obj in enumerate(desc["objects"]):
        d.update(_shapes(mi, obj, k))
    return mi.load_dict(d)


def tonemap(rgb: np.ndarray) -> np.ndarray:
    """Luminance of a linear RGB render, normalised and gamma-encoded into [0, 1].

    .. math:: Y = 0.2126 R + 0.7152 G + 0.0722 B, \\qquad
              I = \\min\\bigl(1, Y / Y_{99\\%}\\bigr)^{1/2.2}

    Parameters
    ----------
    rgb : ndarray, shape (H, W, 3)
        Linear radiance.

    Returns
    -------
    ndarray, shape (H, W), float32

    Thesis: §3.3.3 (the intensity image is the guidance image :math:`g`)
    """
    rgb = np.asarray(rgb, np.float64)
    if rgb.ndim != 3 or rgb.shape[2] < 3:
        raise ValueError(f"tonemap: rgb must have shape (H, W, 3), got {rgb.shape}")
    y = np.clip(rgb[..., 0] * 0.2126 + rgb[..., 1] * 0.7152 + rgb[..., 2] * 0.0722, 0, None)
    ref = np.percentile(y, 99)
    y = y / ref if ref > 0 else y
    return np.clip(y, 0, 1).astype(np.float32) ** np.float32(1 / 2.2)


def render_scene(desc: dict, height: int, width: int, *, spp: int = 4,
                 threads: int | None = None) -> dict:
    """Render depth, disparity and intensity of one scene description.

    .. math:: Z = t\\cos\\theta + n, \\qquad d = \\frac{fB}{Z}

    Parameters
    ----------
    desc : dict
        Scene description (:func:`thesislib.depth.scenes.random_scene`).
    height, width : int
        :math:`H, W` of the maps.
    spp : int
        Samples per pixel of the path-traced intensity image (the depth uses 1, at the
        pixel centre).
    threads : int, optional
        Dr.Jit/Mitsuba worker threads (default: leave as is).

    Returns
    -------
    dict
        ``disparity``, ``depth``, ``intensity`` (float32, (H, W)), ``valid`` (bool) and
        ``focal``, ``baseline`` (floats).

    Raises
    ------
    ValueError
        If a size or ``spp`` is not a positive integer.
    RuntimeError
        If a pixel misses every surface or the depth AOV disagrees with the position AOV.

    Thesis: §3.3.3 (intensity and depth map per scene)
    """
    for name, v in (("height", height), ("width", width), ("spp", spp)):
        if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 1:
            raise ValueError(f"render_scene: {name} must be a positive integer, got {v!r}")
    mi = _mi(threads)
    scene = mitsuba_scene(desc, height, width, spp)
    seed = int(desc["sampler_seed"])
    aov = mi.load_dict({"type": "aov", "aovs": "dd:depth,pp:position"})
    a = np.array(mi.render(scene, sensor=0, integrator=aov, seed=seed, spp=1), dtype=np.float64)
    t, pz = a[..., 0], a[..., 3]
    valid = t > 0
    if not valid.all():
        raise RuntimeError(f"render_scene: {int((~valid).sum())} pixels see no surface; "
                           "the background wall must cover the field of view")
    focal = focal_length(width, desc["camera"]["fov_x_deg"])
    z = ray_distance_to_zdepth(t, focal, desc["camera"]["near_clip"])
    if np.abs(z - pz).max() > 1e-3 * z.max():
        raise RuntimeError("render_scene: z-depth from the depth AOV disagrees with the position "
                           f"AOV by {np.abs(z - pz).max():.3g}")
    baseline = choose_baseline(float(z.min()), float(z.max()), focal, desc["baseline_u"])
    disparity = depth_to_disparity(z, focal, baseline)
    path = mi.load_dict({"type": "path", "max_depth": 3})
    rgb = np.array(mi.render(scene, sensor=1, integrator=path, seed=seed, spp=spp))
    return {"disparity": disparity.astype(np.float32), "depth": z.astype(np.float32),
            "intensity": tonemap(rgb), "valid": valid, "focal": float(focal),
            "baseline": float(baseline)}


# ----------------------------------------------------------------------------- files
def sample_path(out: str | os.PathLike, split: str, index: int) -> Path:
    """Path of sample ``index`` of ``split``: ``<out>/<split>/<index:05d>.npz``.

    .. math:: \\texttt{out}/\\ell/i.\\texttt{npz}

    Parameters
    ----------
    out : path-like
    split : {"train", "val"}
    index : int

    Returns
    -------
    pathlib.Path

    Thesis: §3.3.3
    """
    _check_split(split, "sample_path")
    return Path(out) / split / f"{int(index):05d}.npz"


def _write_npz_atomic(path: Path, arrays: dict) -> None:
    """Write an uncompressed ``.npz`` with fixed zip timestamps, atomically."""
    with atomic_path(path) as tmp:
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
            for key, value in arrays.items():
                buf = io.BytesIO()
                np.lib.format.write_array(buf, np.asanyarray(value), allow_pickle=False)
                info = zipfile.ZipInfo(key + ".npy", date_time=(1980, 1, 1, 0, 0, 0))
                info.compress_type = zipfile.ZIP_DEFLATED
                zf.writestr(info, buf.getvalue(), compresslevel=1)


def render_sample(seed: int, split: str, index: int, height: int, width: int, *,
                  spp: int = 4, version: int = 1, threads: int | None = None) -> dict:
    """Render sample ``index`` of ``split`` (a function of ``(seed, split, index)`` only).

    .. math:: \\text{sample}_{s,\\ell,i} = \\text{render}(\\text{scene}(\\text{rng}_{s,\\ell,i}))

    Parameters
    ----------
    seed, split, index
        See :func:`sample_rng`.
    height, width : int
        :math:`H, W`.
    spp : int
        Samples per pixel of the intensity image.
    version : int
        Scene generator version.
    threads : int, optional
        Mitsuba worker threads.

    Returns
    -------
    dict
        The arrays of the data contract and ``meta`` (a dict).

    Thesis: §3.3.3
    """
    import mitsuba

    rng = sample_rng(seed, split, index)
    desc = random_scene(rng, height, width, version=version)
    r = render_scene(desc, height, width, spp=spp, threads=threads)
    meta = {"seed": int(seed), "split": split, "index": int(index), "generator_version": version,
            "height": int(height), "width": int(width), "focal": r["focal"],
            "baseline": r["baseline"], "near_clip": desc["camera"]["near_clip"],
            "depth": "z-depth (distance to the image plane), pixel centres",
            "disparity_range": [float(r["disparity"].min()), float(r["disparity"].max())],
            "variant": VARIANT, "mitsuba_version": mitsuba.__version__, "spp": int(spp),
            "integrators": {"depth": "aov (depth, position), 1 spp stratified unjittered",
                            "intensity": "path max_depth=3"},
            "scene": desc}
    return {k: r[k] for k in _ARRAYS} | {"meta": meta}


def save_sample(path: str | os.PathLike, sample: dict) -> None:
    """Write a sample atomically in the data contract's format (``meta`` as JSON).

    .. math:: \\texttt{tmp} \\rightarrow \\texttt{path} \\;(\\texttt{os.replace})

    Parameters
    ----------
    path : path-like
    sample : dict
        As returned by :func:`render_sample`.

    Raises
    ------
    ValueError
        If an array of the contract is missing or has the wrong dtype or shape.

    Thesis: §3.3.3
    """
    missing = [k for k in _ARRAYS + ("meta",) if k not in sample]
    if missing:
        raise ValueError(f"save_sample: sample lacks {missing}")
    shape = np.shape(sample["disparity"])
    arrays = {}
    for k in _ARRAYS:
        a = np.asarray(sample[k])
        want = np.bool_ if k == "valid" else np.float32
        if a.dtype != want or a.shape != shape or a.ndim != 2:
            raise ValueError(f"save_sample: {k} must be {np.dtype(want)} of shape {shape}, "
                             f"got {a.dtype} {a.shape}")
        arrays[k] = a
    meta = sample["meta"]
    arrays["meta"] = np.array(meta if isinstance(meta, str) else json.dumps(meta, sort_keys=True))
    _write_npz_atomic(Path(path), arrays)


def load_sample(path: str | os.PathLike) -> dict:
    """Read a rendered sample: the four arrays and ``meta`` parsed from JSON.

    .. math:: (d, Z, g, \\text{valid}, \\text{meta})

    Parameters
    ----------
    path : path-like
        A ``.npz`` written by :func:`save_sample`.

    Returns
    -------
    dict
        ``disparity``, ``depth``, ``intensity`` (float32, (H, W)), ``valid`` (bool (H, W)),
        ``meta`` (dict).

    Raises
    ------
    FileNotFoundError
        If ``path`` does not exist.
    ValueError
        If the file lacks an entry of the data contract or is not a valid ``.npz``.

    Thesis: §3.3.3
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"load_sample: no such file {path}")
    if not zipfile.is_zipfile(path):
        raise ValueError(f"load_sample: {path} is not a readable .npz (not a zip archive)")
    try:
        with np.load(path, allow_pickle=False) as z:
            missing = [k for k in _ARRAYS + ("meta",) if k not in z.files]
            if missing:
                raise ValueError(f"load_sample: {path} lacks {missing}")
            out = {k: z[k] for k in _ARRAYS}
            out["meta"] = json.loads(str(z["meta"]))
    except (zipfile.BadZipFile, OSError, EOFError) as e:
        raise ValueError(f"load_sample: {path} is not a readable .npz ({e})") from e
    return out


def list_samples(out: str | os.PathLike, split: str) -> list[Path]:
    """Finished samples of a split, sorted by index (temporary files are not listed).

    .. math:: \\{\\texttt{out}/\\ell/i.\\texttt{npz}\\}_i

    Parameters
    ----------
    out : path-like
    split : {"train", "val"}

    Returns
    -------
    list of pathlib.Path

    Raises
    ------
    ValueError
        If ``split`` is unknown.

    Thesis: §3.3.3
    """
    _check_split(split, "list_samples")
    d = Path(out) / split
    if not d.is_dir():
        return []
    return sorted(p for p in d.glob("[0-9][0-9][0-9][0-9][0-9].npz") if p.is_file())


def render_split(out: str | os.PathLike, split: str, n: int, height: int, width: int, *,
                 seed: int = 0, spp: int = 4, version: int = 1, threads: int | None = 1,
                 progress: bool = True, first: int = 0) -> list[Path]:
    """Render samples ``first .. n-1`` of a split, skipping finished ones (resume).

    .. math:: \\{\\text{sample}_{s,\\ell,i}\\}_{i=\\text{first}}^{n-1}

    Every sample has its own random stream (:func:`sample_rng`), so disjoint index ranges can be
    rendered by separate processes (``first``) and give the same files as one run.

    Parameters
    ----------
    out : path-like
        Output folder (``<out>/<split>/<i:05d>.npz``).
    split : {"train", "val"}
    n : int
        Number of samples, >= 1.
    height, width : int
    seed, spp, version, threads
        See :func:`render_sample`.
    progress : bool
        Show a tqdm progress bar.
    first : int
        Index of the first sample to render, ``0 <= first < n``.

    Returns
    -------
    list of pathlib.Path
        The ``n - first`` sample files.

    Raises
    ------
    ValueError
        On a bad argument (named in the message).

    Thesis: §3.3.3, §3.4 (750 training, 25 validation maps)
    """
    from tqdm import tqdm

    _check_split(split, "render_split")
    for name, v in (("n", n), ("height", height), ("width", width), ("spp", spp)):
        if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 1:
            raise ValueError(f"render_split: {name} must be a positive integer, got {v!r}")
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"render_split: seed must be a non-negative integer, got {seed!r}")
    if version not in GENERATOR_VERSIONS:
        raise ValueError(f"render_split: version must be one of {GENERATOR_VERSIONS}, got {version!r}")
    if not isinstance(first, (int, np.integer)) or isinstance(first, bool) or not 0 <= first < n:
        raise ValueError(f"render_split: first must be an integer in [0, n) = [0, {n}), got {first!r}")
    paths = [sample_path(out, split, i) for i in range(first, n)]
    todo = [k for k, p in enumerate(paths) if not p.is_file()]
    bar = tqdm(total=len(paths), initial=len(paths) - len(todo), desc=f"render {split}", unit="map",
               disable=not progress, file=sys.stderr)
    for k in todo:
        sample = render_sample(seed, split, first + k, height, width, spp=spp, version=version,
                               threads=threads)
        save_sample(paths[k], sample)
        bar.update(1)
    bar.close()
    return paths


def main(argv: list[str] | None = None) -> int:
    """CLI: render a split of the synthetic training data into the cache.

    .. math:: \\{\\text{sample}_{s,\\ell,i}\\}_{i=0}^{n-1}

    Parameters
    ----------
    argv : list of str, optional

    Returns
    -------
    int
        Exit status.

    Thesis: §3.3.3, §3.4
    """
    p = argparse.ArgumentParser(prog="python -m thesislib.depth.render",
                                description="Render synthetic depth/intensity maps (Mitsuba 3).")
    p.add_argument("--n", type=int, required=True, help="number of samples (thesis: 750 / 25)")
    p.add_argument("--size", type=int, nargs=2, metavar=("H", "W"), default=(622, 810))
    p.add_argument("--first", type=int, default=0,
                   help="render samples first..n-1 only (split a long run over processes)")
    p.add_argument("--split", choices=SPLITS, default="train")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=None, help=f"default {default_out()}")
    p.add_argument("--spp", type=int, default=4, help="samples per pixel of the intensity image")
    p.add_argument("--version", type=int, default=1, help="scene generator version")
    p.add_argument("--threads", type=int, default=1, help="Mitsuba worker threads")
    p.add_argument("--no-progress", action="store_true")
    a = p.parse_args(argv)
    for name in ("n", "spp", "threads"):
        if getattr(a, name) < 1:
            p.error(f"--{name} must be >= 1, got {getattr(a, name)}")
    if min(a.size) < 1:
        p.error(f"--size must be two positive integers H W, got {a.size}")
    if a.seed < 0:
        p.error(f"--seed must be >= 0, got {a.seed}")
    if a.version not in GENERATOR_VERSIONS:
        p.error(f"--version must be one of {GENERATOR_VERSIONS}, got {a.version}")
    if not 0 <= a.first < a.n:
        p.error(f"--first must lie in [0, --n) = [0, {a.n}), got {a.first}")
    out = a.out if a.out is not None else default_out()
    render_split(out, a.split, a.n, a.size[0], a.size[1], seed=a.seed, spp=a.spp,
                 version=a.version, threads=a.threads, progress=not a.no_progress, first=a.first)
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
