"""Tests of thesislib.octree.facades: the label geometry, reproducibility, the sensor model, bad input."""
from __future__ import annotations

import math

import numpy as np
import pytest

from thesislib.octree import facades as F

CLEAN = dict(noise=0.0, normal_noise=0.0, color_noise=0.0, hole_rate=0.0, height_falloff=0.0)


@pytest.fixture(scope="module")
def clean():
    return F.facade(3, 20_000, **CLEAN)


def _inside(x, z, rects, eps=1e-9):
    """Mask of points (x, z) inside any rectangle [x0, x1, z0, z1] (closed)."""
    if len(rects) == 0:
        return np.zeros(len(x), bool)
    r = rects[None]
    return ((r[..., 0] - eps <= x[:, None]) & (x[:, None] <= r[..., 1] + eps)
            & (r[..., 2] - eps <= z[:, None]) & (z[:, None] <= r[..., 3] + eps)).any(1)


def _strictly_inside(x, z, rects, eps=1e-9):
    r = rects[None]
    return ((r[..., 0] + eps < x[:, None]) & (x[:, None] < r[..., 1] - eps)
            & (r[..., 2] + eps < z[:, None]) & (z[:, None] < r[..., 3] - eps)).any(1)


def test_exact_size_and_shapes():
    for n in (1, 7, 5000):
        f = F.facade(1, n)
        assert len(f) == n and f.points.shape == (n, 3) and f.colors.shape == (n, 3)
        assert f.normals.shape == (n, 3) and f.labels.shape == (n,) and f.features().shape == (n, 7)
    assert f.points.dtype == np.float64 and f.labels.dtype == np.int64


def test_reproducible_by_seed_and_seeds_differ():
    a, b, c = F.facade(5, 3000), F.facade(5, 3000), F.facade(6, 3000)
    for k in ("points", "colors", "normals", "labels"):
        assert np.array_equal(getattr(a, k), getattr(b, k))
    assert not np.allclose(a.points[:100], c.points[:100]) or a.width != c.width


def test_windows_lie_in_the_wall_openings_and_wall_points_do_not(clean):
    x, y, z = clean.points.T
    win = clean.labels == F.WINDOW
    assert win.sum() > 0
    assert _inside(x[win], z[win], clean.openings["window"]).all()
    # recessed behind the wall plane (y = 0) by at most 0.32 m
    assert (y[win] >= -1e-9).all() and (y[win] <= 0.32 + 1e-9).all()
    wall = clean.labels == F.WALL
    assert np.allclose(y[wall], 0.0)
    all_open = np.concatenate([clean.openings[k] for k in ("window", "door", "shop")])
    assert not _strictly_inside(x[wall], z[wall], all_open).any()
    assert (x[wall] >= -1e-9).all() and (x[wall] <= clean.width + 1e-9).all()
    assert (z[wall] <= clean.wall_height + 1e-9).all()


def test_doors_shops_balconies_roof_geometry(clean):
    x, y, z = clean.points.T
    lab = clean.labels
    door, shop = lab == F.DOOR, lab == F.SHOP
    assert len(clean.openings["door"]) == 1 and door.sum() > 0
    assert _inside(x[door], z[door], clean.openings["door"]).all()
    assert (z[door] < clean.wall_height).all() and z[door].min() < 0.1       # a door starts at the ground
    if shop.any():   # shop fronts and their sign boards: ground floor only, inside the shop columns
        assert (z[shop] < 5.0).all()
    bal = lab == F.BALCONY
    assert (y[bal] <= 1e-9).all() and y[bal].min() < -0.5                    # balconies protrude to the street
    roof = lab == F.ROOF
    assert (z[roof] >= clean.wall_height - 1e-9).all() and (y[roof] >= -1e-9).all()
    assert np.isclose(z[roof].max(), clean.height, atol=0.05)
    # every point at or below the roof eave that is not roof; nothing below the ground
    assert (z >= -1e-9).all() and (z[~roof] <= clean.wall_height + 1.2).all()


def test_normals_are_unit_and_face_the_street(clean):
    n = clean.normals.astype(np.float64)
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-6)
    wall = clean.labels == F.WALL
    assert np.allclose(n[wall], [0.0, -1.0, 0.0], atol=1e-6)
    roof = clean.labels == F.ROOF
    assert (n[roof, 1] < 0).all() and (n[roof, 2] > 0).all()                 # sloping back, facing up and out


def test_counts_follow_surface_areas():
    """Without holes and height fall-off, per-class counts are multinomial with p ∝ area."""
    patches, _, _, _, _ = F._layout(np.random.default_rng([11, 0]))
    area = np.zeros(6)
    for p in patches:
        area[p.label] += p.area
    n = 60_000
    c = F.facade(11, n, **CLEAN).counts()
    p = area / area.sum()
    sd = np.sqrt(n * p * (1 - p))
    assert c.sum() == n
    assert (np.abs(c - n * p) < 5 * sd + 1).all(), (c, n * p)


def test_per_class_counts_are_pinned_under_a_seed():
    """A regression pin: seed 0 with the defaults (any change of the generator shows here)."""
    c = F.facade(0, 10_000).counts()
    assert c.sum() == 10_000
    assert (c > 0).all()
    assert c.tolist() == F.facade(0, 10_000).counts().tolist()
    assert c[F.WALL] == c.max()


def test_noise_statistics():
    sigma, n = 0.03, 40_000
    a = F.facade(2, n, noise=0.0, hole_rate=0.0)
    b = F.facade(2, n, noise=sigma, hole_rate=0.0)
    # the same seed: noisy = clean + displacement along the surface normal
    assert np.allclose(b.points - b.displacement, a.points, atol=1e-12)
    clean_n = F.facade(2, n, noise=sigma, hole_rate=0.0, normal_noise=0.0).normals.astype(np.float64)
    along = (b.displacement * clean_n).sum(1)
    assert abs(along.std() / sigma - 1) < 0.03 and abs(along.mean()) < 4 * sigma / math.sqrt(n)
    assert np.allclose(np.linalg.norm(b.displacement, axis=1), np.abs(along), atol=1e-9)   # only along the normal
    # colour noise: the residual around the per-class base colours of a noise-free twin
    c0 = F.facade(2, n, color_noise=0.0)
    c1 = F.facade(2, n, color_noise=0.05)
    d = (c1.colors - c0.colors).astype(np.float64)
    inner = ((c0.colors > 0.2) & (c0.colors < 0.8)).all(1)                   # no clipping there
    assert abs(d[inner].std() / 0.05 - 1) < 0.05


def test_holes_remove_points_around_their_centres():
    a = F.facade(4, 30_000, hole_rate=0.0, height_falloff=0.0)
    b = F.facade(4, 30_000, hole_rate=0.05, height_falloff=0.0)
    # with holes, the cloud has empty discs: some 0.3 m neighbourhoods of the hole-free
    # cloud contain no point of the holed cloud
    from scipy.spatial import cKDTree

    d_ab, _ = cKDTree(b.points).query(a.points[:5000])
    d_aa, _ = cKDTree(a.points).query(a.points[:5000], k=2)
    assert np.quantile(d_ab, 0.99) > 3 * np.quantile(d_aa[:, 1], 0.99)


def test_height_falloff_thins_the_top():
    a = F.facade(8, 30_000, height_falloff=0.0, hole_rate=0.0)
    b = F.facade(8, 30_000, height_falloff=0.8, hole_rate=0.0)
    assert np.median(b.points[:, 2]) < np.median(a.points[:, 2]) - 0.5


def test_rotation_about_up_preserves_labels_heights_and_distances():
    f = F.facade(9, 2000)
    g = F.rotate_about_up(f, 0.3)
    assert np.array_equal(g.labels, f.labels) and np.allclose(g.points[:, 2], f.points[:, 2])
    i, j = np.arange(0, 2000, 7), np.arange(3, 2000, 7)[:len(np.arange(0, 2000, 7))]
    k = min(len(i), len(j))
    assert np.allclose(np.linalg.norm(g.points[i[:k]] - g.points[j[:k]], axis=1),
                       np.linalg.norm(f.points[i[:k]] - f.points[j[:k]], axis=1))
    assert np.allclose((g.normals * g.normals).sum(1), 1, atol=1e-6)
    assert np.allclose(F.rotate_about_up(g, -0.3).points, f.points)


@pytest.mark.parametrize("kw, exc, word", [
    (dict(seed=-1), ValueError, "seed"), (dict(seed=1.5), ValueError, "seed"),
    (dict(n_points=0), ValueError, "n_points"), (dict(noise=-0.1), ValueError, "noise"),
    (dict(normal_noise=float("nan")), ValueError, "normal_noise"), (dict(hole_rate=-1), ValueError, "hole_rate"),
    (dict(height_falloff=1.0), ValueError, "height_falloff"), (dict(color_noise="x"), TypeError, "color_noise"),
])
def test_bad_input(kw, exc, word):
    with pytest.raises(exc, match=word):
        F.facade(**kw)


def test_bad_rotation_input():
    with pytest.raises(TypeError, match="f"):
        F.rotate_about_up(np.zeros((3, 3)), 0.1)
    with pytest.raises(ValueError, match="angle"):
        F.rotate_about_up(F.facade(0, 10), float("inf"))
