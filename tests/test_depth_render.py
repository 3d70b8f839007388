"""Mitsuba 3 rendering of the synthetic depth data (thesislib.depth.render, §3.3.3).

The depth checks are analytic: a tilted plane and a sphere, intersected in closed form with
the pinhole ray through each pixel centre, against Mitsuba's ``aov`` depth converted to
z-depth. A half-pixel shift or a ray distance left unconverted fails them by orders of
magnitude more than the tolerance.
"""
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from thesislib.depth import render as R
from thesislib.depth.scenes import random_scene

H, W = 24, 32


def _empty_scene(z=10.0, tilt_x=0.0, tilt_y=0.0, objects=()):
    desc = random_scene(np.random.default_rng(0), H, W)
    desc["wall"].update(z=z, tilt_x=tilt_x, tilt_y=tilt_y)
    desc["objects"] = list(objects)
    return desc


def _pixel_rays(h, w, focal):
    """World-space directions (z = 1) through the pixel centres (Mitsuba: +x left, +y up)."""
    j = np.arange(w) + 0.5
    i = np.arange(h) + 0.5
    u = -(j[None, :] - w / 2) / focal * np.ones((h, 1))
    v = -(i[:, None] - h / 2) / focal * np.ones((1, w))
    return np.stack([u, v, np.ones((h, w))], axis=-1)


def _rot(axis, deg):
    return R._rotation_matrix(list(axis) + [deg])


@pytest.mark.parametrize("tilt", [(0.0, 0.0), (12.0, -9.0), (-15.0, 15.0)])
def test_depth_of_a_tilted_plane_matches_the_analytic_z_depth(tilt):
    z0 = 10.0
    r = R.render_scene(_empty_scene(z0, *tilt), H, W, spp=1, threads=1)
    f = r["focal"]
    n = _rot((1, 0, 0), tilt[0]) @ _rot((0, 1, 0), tilt[1]) @ np.array([0.0, 0, 1])
    rays = _pixel_rays(H, W, f)
    z = (n @ np.array([0, 0, z0])) / (rays @ n)  # plane n.p = n.c along p = Z * ray
    np.testing.assert_allclose(r["depth"], z, rtol=2e-5)
    if tilt != (0.0, 0.0):  # half a pixel off would be visible
        shifted = (n @ np.array([0, 0, z0])) / (_pixel_rays(H, W, f) @ n + 0.5 / f * n[0])
        assert np.abs(shifted - r["depth"]).max() > 100 * np.abs(z - r["depth"]).max()
    assert r["valid"].all()


def test_depth_of_a_sphere_matches_the_ray_sphere_intersection():
    c, rho = np.array([0.3, -0.2, 6.0]), 0.9
    sphere = {"kind": "sphere", "radius": rho, "bounding_radius": rho, "center": list(c),
              "rotation": [0.0, 0.0, 1.0, 30.0],
              "material": {"texture": "brick", "tiles": 1.0, "tint": [1, 1, 1], "albedo": 0.8}}
    r = R.render_scene(_empty_scene(10.0, objects=[sphere]), H, W, spp=1, threads=1)
    rays = _pixel_rays(H, W, r["focal"])
    w = rays / np.linalg.norm(rays, axis=-1, keepdims=True)
    b = w @ c
    disc = b**2 - (c @ c - rho**2)
    hit = disc > 0.05  # away from the silhouette
    t = b - np.sqrt(np.where(hit, disc, 0))
    z = t * w[..., 2]
    assert hit.sum() > 50
    np.testing.assert_allclose(r["depth"][hit], z[hit], rtol=2e-5)
    np.testing.assert_allclose(r["depth"][disc < -0.05], 10.0, rtol=2e-5)  # the wall


def test_ray_distance_to_z_depth_inverts_the_pinhole_geometry():
    f, n = 40.0, 0.01
    z = np.full((5, 7), 3.0)
    cos = R.ray_cosines(5, 7, f)
    assert cos[2, 3] == 1.0  # odd H, W: the centre pixel's ray is the optical axis
    even = R.ray_cosines(4, 6, f)  # even: the nearest pixel centres are half a pixel off
    assert even[2, 3] == pytest.approx(1 / math.sqrt(1 + 2 * (0.5 / f) ** 2))
    t = (z - n) / cos  # from the near plane along the unit ray
    np.testing.assert_allclose(R.ray_distance_to_zdepth(t, f, n), z)
    with pytest.raises(ValueError, match="t must be 2-D"):
        R.ray_distance_to_zdepth(np.ones(3), f)
    with pytest.raises(ValueError, match="focal"):
        R.ray_cosines(2, 2, 0.0)


@settings(max_examples=60, deadline=None)
@given(z_min=st.floats(0.1, 100), ratio=st.floats(1.0, 220 / 70), u=st.floats(0, 1),
       f=st.floats(10, 5000))
def test_baseline_maps_the_depth_range_into_the_benchmark_disparities(z_min, ratio, u, f):
    z = np.array([z_min, z_min * ratio])
    b = R.choose_baseline(z[0], z[1], f, u)
    d = R.depth_to_disparity(z, f, b)
    lo, hi = R.DISPARITY_RANGE
    assert lo * (1 - 1e-9) <= d.min() and d.max() <= hi * (1 + 1e-9)


def test_baseline_rejects_a_depth_range_that_does_not_fit():
    with pytest.raises(ValueError, match="depth ratio"):
        R.choose_baseline(1.0, 3.5, 100.0, 0.5)
    with pytest.raises(ValueError, match="u must be"):
        R.choose_baseline(1.0, 2.0, 100.0, 1.5)
    with pytest.raises(ValueError, match="depth must be finite"):
        R.depth_to_disparity(np.array([1.0, 0.0]), 1.0, 1.0)


def test_a_rendered_sample_fulfils_the_data_contract(tmp_path):
    s = R.render_sample(5, "train", 3, H, W, spp=2, threads=1)
    for k in ("disparity", "depth", "intensity"):
        assert s[k].dtype == np.float32 and s[k].shape == (H, W)
    assert s["valid"].dtype == np.bool_ and s["valid"].all()
    lo, hi = R.DISPARITY_RANGE
    assert lo - 1e-3 <= s["disparity"].min() and s["disparity"].max() <= hi + 1e-3
    m = s["meta"]
    np.testing.assert_allclose(s["disparity"], m["focal"] * m["baseline"] / s["depth"], rtol=1e-5)
    assert 0 <= s["intensity"].min() and s["intensity"].max() <= 1
    assert (m["seed"], m["split"], m["index"], m["variant"]) == (5, "train", 3, "scalar_rgb")
    p = R.sample_path(tmp_path, "train", 3)
    R.save_sample(p, s)
    back = R.load_sample(p)
    for k in ("disparity", "depth", "intensity", "valid"):
        np.testing.assert_array_equal(back[k], s[k])
    assert back["meta"] == json.loads(json.dumps(m))
    assert R.list_samples(tmp_path, "train") == [p] and R.list_samples(tmp_path, "val") == []


def test_splits_and_indices_have_disjoint_random_streams():
    draws = {(s, i): R.sample_rng(0, s, i).integers(2**62) for s in R.SPLITS for i in range(4)}
    assert len(set(draws.values())) == len(draws)
    assert R.sample_rng(0, "val", 2).integers(2**62) == draws[("val", 2)]


def _cli(out, n, extra=()):
    env = dict(os.environ, OMP_NUM_THREADS="1")
    return [sys.executable, "-m", "thesislib.depth.render", "--n", str(n), "--size", "16", "20",
            "--split", "val", "--seed", "2", "--spp", "1", "--out", str(out), "--no-progress",
            *extra], env


def test_a_killed_run_resumes_to_bit_identical_files(tmp_path):
    n, k = 4, 2
    cmd, env = _cli(tmp_path / "a", n)
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        t0 = time.time()
        while len(R.list_samples(tmp_path / "a", "val")) < k and time.time() - t0 < 300:
            assert proc.poll() is None, "the renderer exited before it was killed"
            time.sleep(0.05)
        proc.kill()
        proc.wait()
    finally:
        if proc.poll() is None:
            proc.kill()
    done = R.list_samples(tmp_path / "a", "val")
    assert k <= len(done) < n
    before = {p.name: p.read_bytes() for p in done}
    subprocess.run(cmd, env=env, check=True, capture_output=True)
    files = R.list_samples(tmp_path / "a", "val")
    assert [p.name for p in files] == [f"{i:05d}.npz" for i in range(n)]
    assert not [p for p in (tmp_path / "a" / "val").iterdir() if p.name.endswith(".tmp")]
    for name, data in before.items():  # finished files were not touched
        assert (tmp_path / "a" / "val" / name).read_bytes() == data
    R.render_split(tmp_path / "b", "val", n, 16, 20, seed=2, spp=1, progress=False)
    for p in files:  # and the whole set equals an uninterrupted run
        assert p.read_bytes() == (tmp_path / "b" / "val" / p.name).read_bytes()
    tail = R.render_split(tmp_path / "c", "val", n, 16, 20, seed=2, spp=1, progress=False, first=2)
    assert [p.name for p in tail] == [f"{i:05d}.npz" for i in range(2, n)]  # a split-off range
    assert sorted(q.name for q in (tmp_path / "c" / "val").iterdir()) == [p.name for p in tail]
    for p in tail:  # renders the same files as the one run
        assert p.read_bytes() == (tmp_path / "b" / "val" / p.name).read_bytes()


def test_cli_and_functions_reject_bad_arguments(tmp_path):
    cmd, env = _cli(tmp_path, 0)
    r = subprocess.run(cmd, env=env, capture_output=True, text=True)
    assert r.returncode == 2 and "--n must be >= 1" in r.stderr
    with pytest.raises(ValueError, match="split"):
        R.render_split(tmp_path, "test", 1, 8, 8)
    with pytest.raises(ValueError, match="spp"):
        R.render_split(tmp_path, "val", 1, 8, 8, spp=0)
    with pytest.raises(ValueError, match="version"):
        R.render_split(tmp_path, "val", 1, 8, 8, version=7)
    for first in (-1, 3, 1.0):
        with pytest.raises(ValueError, match="first"):
            R.render_split(tmp_path, "val", 3, 8, 8, first=first)
    cmd, env = _cli(tmp_path, 2, ["--first", "2"])
    r = subprocess.run(cmd, env=env, capture_output=True, text=True)
    assert r.returncode == 2 and "--first must lie in [0, --n)" in r.stderr
    with pytest.raises(ValueError, match="seed"):
        R.sample_rng(-1, "train", 0)
    with pytest.raises(ValueError, match="lacks"):
        R.save_sample(tmp_path / "x.npz", {"depth": np.ones((2, 2), np.float32)})
    with pytest.raises(FileNotFoundError):
        R.load_sample(tmp_path / "missing.npz")
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="not a readable"):
        R.load_sample(bad)


def test_default_cache_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("THESISLIB_CACHE", str(tmp_path))
    assert R.default_out() == Path(tmp_path) / "renders"
    monkeypatch.delenv("THESISLIB_CACHE")
    assert R.default_out() == Path.home() / ".cache" / "thesislib" / "renders"
