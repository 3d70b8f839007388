"""Procedural, labelled facade point clouds in the spirit of RueMonge2014 / VarCity (§4.4.3).

The thesis segments the coloured multi-view-stereo point cloud of Haussmannian facades of the
VarCity (RueMonge2014) data set. That data cannot be had here, so this module builds facades of
the same kind from a seed: a stone wall with a regular grid of recessed windows, a ground floor
of shop fronts and one door, continuous balconies on the second and the top floor and small
balconettes elsewhere, and a sloped (mansard) roof. Every point carries the features the
thesis feeds to the network -- colour, normal vector and height above the ground -- and one of
the labels of :data:`CLASSES`.

Labels: RueMonge2014 has L = {window, wall, balcony, door, roof, sky, shop}. Its "sky" marks
reconstruction outliers in the sky; a procedural facade has none, so the label set here is
*sky-free*: the six classes of :data:`CLASSES` (the thesis's order with sky removed); the means
of Eq. (4.17)-(4.18) run over these six.

Coordinates, in metres: x along the facade (0 ... width), y into the building (the wall plane
is y = 0, the street is y < 0, so the wall's outward normal is (0, -1, 0)), z up (the ground
is z = 0). Windows, doors and shop fronts are recessed into openings of the wall plane (their
reveals belong to them); balconies protrude towards the street.

Sensor model (multi-view stereo like): points are sampled uniformly by area, thinned with
height (fewer points far from the street-level camera), cut by random holes (discs with no
points, as occlusions and texture-less patches leave them), displaced along the surface
normal by Gaussian noise of standard deviation ``noise``; normals are perturbed by
``normal_noise`` (radians) and colours by ``color_noise``.

Reproducibility: layout, sampling, holes and noise use four independent random streams
``numpy.random.default_rng([seed, k])``, so the same seed gives the same facade with or
without noise (the noise-free points are the noisy ones minus the displacement).

Thesis: §4.4.3 (Experimental Set-Up: the coloured facade point cloud, features colour, normal, height)
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from thesislib._validate import check_int, check_interval, check_nonneg

#: The labels, in the thesis's order (§4.4.3) without "sky" (see the module docstring).
CLASSES: tuple[str, ...] = ("window", "wall", "balcony", "door", "roof", "shop")
#: RueMonge2014's full label set as the thesis lists it.
THESIS_CLASSES: tuple[str, ...] = ("window", "wall", "balcony", "door", "roof", "sky", "shop")
WINDOW, WALL, BALCONY, DOOR, ROOF, SHOP = range(6)
#: Display colours (RGB in [0, 1]) of the labels, for plots.
LABEL_COLORS = np.array([[0.10, 0.45, 0.95], [0.85, 0.80, 0.65], [0.60, 0.10, 0.70],
                         [0.95, 0.55, 0.05], [0.35, 0.35, 0.35], [0.10, 0.75, 0.30]])
#: Feature channels of :meth:`Facade.features`.
FEATURES: tuple[str, ...] = ("r", "g", "b", "nx", "ny", "nz", "height")


@dataclass(frozen=True)
class Facade:
    """A labelled facade point cloud with per-point colour, normal and height.

    .. math:: \\mathcal{P} = \\{(p_i, c_i, n_i, z_i, l_i)\\}_{i=1}^P, \\qquad
              p_i \\in \\mathbb{R}^3, \\ c_i \\in [0,1]^3, \\ \\lVert n_i \\rVert = 1, \\ l_i \\in \\{0, \\dots, 5\\}

    Attributes
    ----------
    points : ndarray (P, 3) float64
        (x, y, z) in metres (see the module docstring for the axes).
    colors : ndarray (P, 3) float32
        RGB in [0, 1].
    normals : ndarray (P, 3) float32
        Unit normals (noisy estimates), oriented towards the street side.
    labels : ndarray (P,) int64
        Index into :data:`CLASSES`.
    displacement : ndarray (P, 3) float64
        The sensor noise added to each point (``points - displacement`` lies on the surface).
    openings : dict
        Label name -> ndarray (k, 4) of the wall's openings ``[x0, x1, z0, z1]`` (window, door, shop).
    width, wall_height, height : float
        Facade width, height of the wall top (roof eave) and of the roof ridge, in metres.
    seed : int

    Thesis: §4.4.3 (the labelled facade point cloud)
    """

    points: np.ndarray
    colors: np.ndarray
    normals: np.ndarray
    labels: np.ndarray
    displacement: np.ndarray
    openings: dict = field(repr=False)
    width: float = 0.0
    wall_height: float = 0.0
    height: float = 0.0
    seed: int = 0

    def __len__(self) -> int:
        return int(self.points.shape[0])

    @property
    def heights(self) -> np.ndarray:
        """Height above the ground :math:`z_i` of every point (P,), in metres."""
        return self.points[:, 2].copy()

    def features(self, height_scale: float = 0.1) -> np.ndarray:
        """The per-point input features (P, 7): colour, normal, scaled height.

        .. math:: f_i = (c_i, n_i, s\\, z_i) \\in \\mathbb{R}^7

        Parameters
        ----------
        height_scale : float
            s, multiplies the height in metres (default 0.1: metres / 10, so that the channel
            has the range of the others for facades up to ~25 m).

        Returns
        -------
        ndarray (P, 7) float32
            Channels :data:`FEATURES`.

        Thesis: §4.4.3 ("we store its associated color, its normal vector, and also the height above the ground")
        """
        s = check_nonneg(height_scale, "height_scale", "Facade.features")
        return np.concatenate([self.colors, self.normals, (s * self.points[:, 2:3]).astype(np.float32)],
                              axis=1).astype(np.float32)

    def counts(self) -> np.ndarray:
        """Points per label (6,), :math:`|\\{i : l_i = k\\}|`.

        Thesis: §4.4.3
        """
        return np.bincount(self.labels, minlength=len(CLASSES))


@dataclass(frozen=True)
class _Patch:
    """A planar parallelogram o + s u + t v, (s, t) in [0, 1]^2, with its label and colour."""

    origin: np.ndarray
    u: np.ndarray
    v: np.ndarray
    label: int
    color: np.ndarray

    @property
    def area(self) -> float:
        return float(np.linalg.norm(np.cross(self.u, self.v)))

    @property
    def normal(self) -> np.ndarray:
        n = np.cross(self.u, self.v)
        return n / np.linalg.norm(n)


def _rect_x(x0, x1, z0, z1, y, label, color) -> _Patch:
    """A rectangle in the plane y = const facing the street, normal u x v = (0, -1, 0)."""
    o = np.array([x0, y, z0], float)
    return _Patch(o, np.array([x1 - x0, 0.0, 0.0]), np.array([0.0, 0.0, z1 - z0]), label, np.asarray(color, float))


def _wall_minus(x_range, z_range, holes, label, color) -> list[_Patch]:
    """The rectangle x_range x z_range (plane y = 0) minus axis-aligned openings, as rectangles.

    Cuts the plane at every opening edge and keeps the cells whose centre lies in no opening.
    """
    xs = np.unique(np.clip(np.r_[x_range, holes[:, 0], holes[:, 1]], *x_range)) if len(holes) else np.array(x_range)
    zs = np.unique(np.clip(np.r_[z_range, holes[:, 2], holes[:, 3]], *z_range)) if len(holes) else np.array(z_range)
    out = []
    for i in range(len(xs) - 1):
        for j in range(len(zs) - 1):
            cx, cz = (xs[i] + xs[i + 1]) / 2, (zs[j] + zs[j + 1]) / 2
            if len(holes) and np.any((holes[:, 0] < cx) & (cx < holes[:, 1]) & (holes[:, 2] < cz) & (cz < holes[:, 3])):
                continue
            out.append(_rect_x(xs[i], xs[i + 1], zs[j], zs[j + 1], 0.0, label, color))
    return out


def _recessed(x0, x1, z0, z1, depth, label, color) -> list[_Patch]:
    """An opening recessed by ``depth``: the back plane (y = depth) and its four reveals."""
    c = np.asarray(color, float)
    return [
        _rect_x(x0, x1, z0, z1, depth, label, c),
        _Patch(np.array([x0, 0.0, z0]), np.array([0.0, depth, 0.0]), np.array([0.0, 0.0, z1 - z0]), label, c),  # left, +x
        _Patch(np.array([x1, 0.0, z0]), np.array([0.0, 0.0, z1 - z0]), np.array([0.0, depth, 0.0]), label, c),  # right, -x
        _Patch(np.array([x0, 0.0, z0]), np.array([x1 - x0, 0.0, 0.0]), np.array([0.0, depth, 0.0]), label, c),  # sill, +z
        _Patch(np.array([x0, 0.0, z1]), np.array([0.0, depth, 0.0]), np.array([x1 - x0, 0.0, 0.0]), label, c),  # lintel, -z
    ]


def _balcony(x0, x1, z, depth, rail, color) -> list[_Patch]:
    """Slab (top, normal +z; front edge) and railing front (normal -y) of a balcony at floor z."""
    c = np.asarray(color, float)
    return [
        _Patch(np.array([x0, -depth, z]), np.array([x1 - x0, 0.0, 0.0]), np.array([0.0, depth, 0.0]), BALCONY, c),
        _rect_x(x0, x1, z - 0.15, z + rail, -depth, BALCONY, c),
    ]


def _layout(rng: np.random.Generator) -> tuple[list[_Patch], dict, float, float, float]:
    """The surfaces of one facade: patches, openings per label, width, wall height, ridge height."""
    n_cols = int(rng.integers(3, 7))
    spacing = rng.uniform(2.6, 3.4)
    width = n_cols * spacing
    g = rng.uniform(3.8, 4.6)                       # ground floor (shops) height
    n_floors = int(rng.integers(3, 6))
    f = rng.uniform(2.9, 3.4)
    wall_top = g + n_floors * f
    stone = np.array([0.86, 0.79, 0.66]) * rng.uniform(0.85, 1.05)
    glass = np.array([0.20, 0.24, 0.30]) * rng.uniform(0.7, 1.3)
    iron = np.array([0.12, 0.12, 0.13]) * rng.uniform(0.8, 1.5)
    roof_c = np.array([0.42, 0.47, 0.55]) * rng.uniform(0.8, 1.1)
    door_c = np.array([0.35, 0.20, 0.10]) if rng.random() < 0.5 else np.array([0.10, 0.25, 0.18])
    ww = spacing * rng.uniform(0.40, 0.55)
    wh = f * rng.uniform(0.55, 0.68)
    recess = rng.uniform(0.18, 0.32)
    patches: list[_Patch] = []
    openings = {"window": [], "door": [], "shop": []}
    # upper floors: windows in every column
    for k in range(n_floors):
        base = g + k * f
        for c in range(n_cols):
            cx = (c + 0.5) * spacing
            x0, x1, z0, z1 = cx - ww / 2, cx + ww / 2, base + 0.22 * f, base + 0.22 * f + wh
            openings["window"].append((x0, x1, z0, z1))
            patches += _recessed(x0, x1, z0, z1, recess, WINDOW, glass * rng.uniform(0.8, 1.2))
    # ground floor: one door, shop fronts (or a window) elsewhere
    door_col = int(rng.integers(n_cols))
    for c in range(n_cols):
        cx = (c + 0.5) * spacing
        if c == door_col:
            dw = rng.uniform(1.2, 1.7)
            x0, x1, z0, z1 = cx - dw / 2, cx + dw / 2, 0.0, g * rng.uniform(0.68, 0.8)
            openings["door"].append((x0, x1, z0, z1))
            patches += _recessed(x0, x1, z0, z1, 0.35, DOOR, door_c)
        elif rng.random() < 0.75:
            sw = spacing * rng.uniform(0.75, 0.88)
            x0, x1, z0, z1 = cx - sw / 2, cx + sw / 2, 0.25, g * 0.78
            openings["shop"].append((x0, x1, z0, z1))
            hue = rng.uniform(0, 1)
            shop_c = 0.25 + 0.6 * np.abs(np.array([math.sin(2 * math.pi * (hue + s)) for s in (0, 1 / 3, 2 / 3)]))
            patches += _recessed(x0, x1, z0, z1, 0.15, SHOP, shop_c)
            patches.append(_rect_x(x0, x1, g * 0.82, g * 0.93, -0.06, SHOP, shop_c * 0.8))   # sign board
        else:
            x0, x1, z0, z1 = cx - ww / 2, cx + ww / 2, 0.9, 0.9 + wh
            openings["window"].append((x0, x1, z0, z1))
            patches += _recessed(x0, x1, z0, z1, recess, WINDOW, glass)
    holes = np.array([o for v in openings.values() for o in v], float).reshape(-1, 4)
    patches += _wall_minus((0.0, width), (0.0, wall_top), holes, WALL, stone)
    # balconies: continuous on the 2nd and the top floor, balconettes elsewhere with probability 0.3
    depth = rng.uniform(0.6, 1.0)
    for k in range(n_floors):
        base = g + k * f
        if k in (1, n_floors - 1):
            patches += _balcony(0.0, width, base, depth, 1.0, iron)
        else:
            for c in range(n_cols):
                if rng.random() < 0.3:
                    cx = (c + 0.5) * spacing
                    patches.append(_rect_x(cx - ww / 2 - 0.1, cx + ww / 2 + 0.1, base + 0.2 * f, base + 0.2 * f + 0.9,
                                           -0.2, BALCONY, iron))
    # mansard roof: sloping back from the eave
    hr, dr = rng.uniform(2.0, 3.5), rng.uniform(1.5, 3.0)
    patches.append(_Patch(np.array([0.0, 0.0, wall_top]), np.array([width, 0.0, 0.0]), np.array([0.0, dr, hr]),
                          ROOF, roof_c))
    return patches, {k: np.array(v, float).reshape(-1, 4) for k, v in openings.items()}, width, wall_top, wall_top + hr


def _check_facade_args(seed, n_points, noise, normal_noise, color_noise, hole_rate, height_falloff):
    seed = check_int(seed, "seed", "facade", minimum=0)
    n_points = check_int(n_points, "n_points", "facade", minimum=1)
    noise = check_nonneg(noise, "noise", "facade")
    normal_noise = check_nonneg(normal_noise, "normal_noise", "facade")
    color_noise = check_nonneg(color_noise, "color_noise", "facade")
    hole_rate = check_nonneg(hole_rate, "hole_rate", "facade")
    height_falloff = check_interval(height_falloff, "height_falloff", "facade", 0.0, 1.0)
    return seed, n_points, noise, normal_noise, color_noise, hole_rate, height_falloff


def facade(seed: int = 0, n_points: int = 50_000, *, noise: float = 0.02, normal_noise: float = 0.1,
           color_noise: float = 0.04, hole_rate: float = 0.02, height_falloff: float = 0.4) -> Facade:
    """One procedural, labelled Haussmann-style facade point cloud, reproducible by ``seed``.

    Surfaces :math:`S_j` (planar patches with label :math:`l_j`, colour :math:`\\bar c_j`, normal
    :math:`\\nu_j`) are sampled by area; a candidate at height z is kept with probability
    :math:`1 - h z / z_\\text{max}` (``height_falloff`` h) and outside every hole disc; then

    .. math:: p_i = q_i + \\epsilon_i \\nu_{j(i)}, \\ \\epsilon_i \\sim \\mathcal{N}(0, \\sigma^2), \\qquad
              n_i = \\frac{\\nu_{j(i)} + \\eta_i}{\\lVert \\nu_{j(i)} + \\eta_i \\rVert}, \\ \\eta_i \\sim
              \\mathcal{N}(0, \\sigma_n^2 I), \\qquad c_i = \\mathrm{clip}_{[0,1]}(\\bar c_{j(i)} + \\xi_i), \\
              \\xi_i \\sim \\mathcal{N}(0, \\sigma_c^2 I)

    where :math:`q_i \\in S_{j(i)}` is uniform by area. Holes: a Poisson number (mean
    ``hole_rate`` per m² of surface) of discs, centres uniform on the surfaces, radii uniform in
    [0.3, 1.2] m; candidates within a disc's radius of its centre (3D distance) are dropped.

    Parameters
    ----------
    seed : int
        >= 0; fixes the layout, the sampling, the holes and the noise (independent streams).
    n_points : int
        P, exactly this many points are returned (any size >= 1).
    noise : float
        σ, standard deviation (m) of the displacement along the surface normal.
    normal_noise : float
        σ_n, per-component standard deviation of the normal perturbation.
    color_noise : float
        σ_c, per-channel standard deviation of the colour noise.
    hole_rate : float
        Mean number of holes per m² of surface (0: none).
    height_falloff : float
        h in [0, 1): how much the density falls from the ground to the top.

    Returns
    -------
    Facade

    Raises
    ------
    TypeError, ValueError
        For a non-integer or negative ``seed``, ``n_points < 1``, negative noise levels or hole
        rate, or ``height_falloff`` outside [0, 1); the message names the argument.

    Thesis: §4.4.3 (Experimental Set-Up: a coloured facade point cloud with labels
    window, wall, balcony, door, roof, shop)
    """
    seed, n_points, noise, normal_noise, color_noise, hole_rate, height_falloff = _check_facade_args(
        seed, n_points, noise, normal_noise, color_noise, hole_rate, height_falloff)
    patches, openings, width, wall_top, ridge = _layout(np.random.default_rng([seed, 0]))
    r_sample, r_holes, r_noise = (np.random.default_rng([seed, k]) for k in (1, 2, 3))
    areas = np.array([p.area for p in patches])
    prob = areas / areas.sum()
    origins = np.stack([p.origin for p in patches])
    us, vs = np.stack([p.u for p in patches]), np.stack([p.v for p in patches])
    # holes: discs centred on the surfaces
    n_holes = int(r_holes.poisson(hole_rate * areas.sum()))
    hj = r_holes.choice(len(patches), size=n_holes, p=prob)
    hs, ht = r_holes.random(n_holes), r_holes.random(n_holes)
    centres = origins[hj] + hs[:, None] * us[hj] + ht[:, None] * vs[hj]
    radii = r_holes.uniform(0.3, 1.2, n_holes)
    kept_j, kept_q = [], []
    n_kept, batch = 0, max(1024, int(1.6 * n_points))
    for _ in range(1000):
        j = r_sample.choice(len(patches), size=batch, p=prob)
        s, t, keep_u = r_sample.random(batch), r_sample.random(batch), r_sample.random(batch)
        q = origins[j] + s[:, None] * us[j] + t[:, None] * vs[j]
        ok = keep_u >= height_falloff * q[:, 2] / ridge
        for c, r in zip(centres, radii):
            ok &= ((q - c) ** 2).sum(1) > r * r
        kept_j.append(j[ok])
        kept_q.append(q[ok])
        n_kept += int(ok.sum())
        if n_kept >= n_points:
            break
    else:  # pragma: no cover - holes cover everything
        raise ValueError("hole_rate: the holes leave no surface to sample; lower it")
    j = np.concatenate(kept_j)[:n_points]
    q = np.concatenate(kept_q)[:n_points]
    nu = np.stack([p.normal for p in patches])[j]
    base_c = np.stack([p.color for p in patches])[j]
    labels = np.array([p.label for p in patches], np.int64)[j]
    disp = r_noise.normal(0.0, 1.0, n_points)[:, None] * noise * nu
    nn_ = nu + normal_noise * r_noise.normal(0.0, 1.0, (n_points, 3))
    nn_ /= np.linalg.norm(nn_, axis=1, keepdims=True)
    col = np.clip(base_c + color_noise * r_noise.normal(0.0, 1.0, (n_points, 3)), 0.0, 1.0)
    return Facade(points=q + disp, colors=col.astype(np.float32), normals=nn_.astype(np.float32), labels=labels,
                  displacement=disp, openings=openings, width=float(width), wall_height=float(wall_top),
                  height=float(ridge), seed=seed)


def rotate_about_up(f: Facade, angle: float) -> Facade:
    """The facade rotated by ``angle`` (radians) about the vertical axis through its centre.

    .. math:: p_i' = R_z(\\alpha)(p_i - m) + m, \\qquad n_i' = R_z(\\alpha) n_i, \\qquad
              m = (\\tfrac{w}{2}, 0, 0)

    Labels, colours and heights are unchanged (the thesis's "minimal random rotations" of the
    training clouds).

    Parameters
    ----------
    f : Facade
    angle : float
        α in radians.

    Returns
    -------
    Facade

    Thesis: §4.4.3 ("we added minimal random rotations to the local point clouds")
    """
    if not isinstance(f, Facade):
        raise TypeError(f"f: needs a Facade, got {type(f).__name__}")
    a = float(angle)
    if not math.isfinite(a):
        raise ValueError(f"angle: must be finite, got {angle!r}")
    c, s = math.cos(a), math.sin(a)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    m = np.array([f.width / 2, 0.0, 0.0])
    return Facade(points=(f.points - m) @ rot.T + m, colors=f.colors,
                  normals=(f.normals.astype(np.float64) @ rot.T).astype(np.float32), labels=f.labels,
                  displacement=f.displacement @ rot.T, openings=f.openings, width=f.width,
                  wall_height=f.wall_height, height=f.height, seed=f.seed)
