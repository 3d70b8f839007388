"""Cameras, Mitsuba depth renders against analytic depth, and the noise of Eq. (4.21)."""
import numpy as np
import pytest
import torch
import trimesh

from thesislib.fusion import views as V

SMALL = dict(fx=351.0 / 8, fy=351.0 / 8, cx=39.5, cy=29.5, width=80, height=60)


def _analytic_sphere_depth(cam, radius):
    jj, ii = np.meshgrid(np.arange(cam.width), np.arange(cam.height))
    ray = np.stack([(jj - cam.cx) / cam.fx, (ii - cam.cy) / cam.fy, np.ones(jj.shape)], -1)
    dw = ray @ cam.rotation                      # world direction of the ray with z_cam = 1
    o = cam.center
    a, b, c = (dw * dw).sum(-1), 2 * dw @ o, o @ o - radius ** 2
    disc = b * b - 4 * a * c
    lam = (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a)   # = z-depth since z_cam(dw) = 1
    hit = disc > 0
    p = o + lam[..., None] * dw
    cos_inc = np.abs((p * dw).sum(-1)) / (radius * np.linalg.norm(dw, axis=-1))
    return np.where(hit, lam, 0.0), hit, cos_inc


def test_look_at_is_a_rigid_pose_that_projects_the_target_to_the_principal_point():
    cam = V.look_at([1.0, -4.0, 2.0], target=[0.1, 0.2, 0.3])
    r = cam.rotation
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)
    np.testing.assert_allclose(cam.center, [1.0, -4.0, 2.0], atol=1e-12)
    u, v, z = cam.project(torch.tensor([[0.1, 0.2, 0.3]], dtype=torch.float64))
    assert float(u) == pytest.approx(cam.cx) and float(v) == pytest.approx(cam.cy)
    assert float(z) == pytest.approx(np.linalg.norm(np.array([0.9, -4.2, 1.7])))
    # world up projects upwards (smaller row), world x to the right for a camera looking along +y
    cam = V.look_at([0, -4.0, 0])
    u, v, _ = cam.project(torch.tensor([[0.5, 0, 0], [0, 0, 0.5]], dtype=torch.float64))
    assert u[0] > cam.cx and v[1] < cam.cy


def test_sphere_cameras_are_equally_spread_at_the_radius():
    cams = V.sphere_cameras(80)
    eyes = np.stack([c.center for c in cams])
    np.testing.assert_allclose(np.linalg.norm(eyes, axis=1), V.RADIUS, atol=1e-9)
    assert abs(eyes.mean(0)).max() < 0.1 * V.RADIUS
    d = np.linalg.norm(eyes[:, None] - eyes[None], axis=-1) + np.eye(80) * 99
    nn = d.min(1)
    assert nn.max() / nn.min() < 1.6                       # a near-uniform spread


def test_input_views_are_nested_and_reproducible():
    sets = [set(V.input_view_indices(n, 3).tolist()) for n in (1, 2, 4, 6)]
    assert all(a <= b for a, b in zip(sets, sets[1:]))
    assert (V.input_view_indices(4, 3) == V.input_view_indices(4, 3)).all()
    assert set(V.input_view_indices(4, 4).tolist()) != sets[2]
    with pytest.raises(ValueError, match="n_views"):
        V.input_view_indices(0, 1)


def test_camera_with_a_non_rotation_pose_is_rejected():
    with pytest.raises(ValueError, match="rotation"):
        V.Camera(np.diag([1.0, 1.0, 0.0]), np.zeros(3))
    with pytest.raises(ValueError, match="eye"):
        V.look_at([0, 0, 0], target=[0, 0, 0])


def test_render_of_a_plane_is_its_constant_z_depth():
    plane = trimesh.Trimesh(vertices=[[-20, -20, 0.3], [20, -20, 0.3], [20, 20, 0.3], [-20, 20, 0.3]],
                            faces=[[0, 1, 2], [0, 2, 3]], process=False)
    cam = V.look_at([0.2, -0.1, 4.0], target=[0.2, -0.1, 0.0], up=[0, 1, 0], **SMALL)
    d = V.render_depths(plane, [cam])[0]
    np.testing.assert_allclose(d, 3.7, atol=2e-5)


def test_render_of_a_sphere_matches_ray_sphere_intersection():
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=1.2)
    cams = V.sphere_cameras(2, **SMALL)
    d = V.render_depths(sphere, cams)
    for k, cam in enumerate(cams):
        exact, hit, cos_inc = _analytic_sphere_depth(cam, 1.2)
        both = hit & (d[k] > 0)
        assert ((d[k] > 0) != hit).sum() <= 0.02 * hit.sum()     # silhouette pixels only
        good = both & (cos_inc > 0.3)
        # faceting of the icosphere (sagitta ~ 1e-3 of the radius), not the camera model
        assert np.abs(d[k][good] - exact[good]).max() < 3e-3
        assert (d[k][~hit & (d[k] > 0)]).size <= 0.02 * hit.sum()


def test_render_bad_input():
    with pytest.raises(TypeError, match="mesh"):
        V.render_depths("mesh", [V.look_at([0, 0, 4.0])])
    with pytest.raises(ValueError, match="square pixels"):
        cam = V.look_at([0, 0, 4.0], fx=100.0, fy=120.0)
        V.render_depths(trimesh.creation.box(), [cam])


def test_noise_is_eq_4_21_reproducible_and_keeps_background():
    d = np.full((4, 60, 80), 3.0, np.float32)
    d[:, :5] = 0
    n1 = V.add_depth_noise(d, 0.02, seed=7)
    n2 = V.add_depth_noise(d, 0.02, seed=7)
    assert np.array_equal(n1, n2)
    assert not np.array_equal(n1, V.add_depth_noise(d, 0.02, seed=8))
    assert (n1[:, :5] == 0).all()
    rel = n1[:, 5:] / 3.0 - 1.0
    assert abs(rel.mean()) < 3 * 0.02 / np.sqrt(rel.size)
    assert rel.std() == pytest.approx(0.02, rel=0.03)
    assert np.array_equal(V.add_depth_noise(d, 0.0, seed=1), d)
    for bad in (np.full((2, 2), np.nan), np.full((2, 2), -1.0), np.full((2, 2), np.inf)):
        with pytest.raises(ValueError, match="depth"):
            V.add_depth_noise(bad, 0.01, 0)
    with pytest.raises(ValueError, match="sigma"):
        V.add_depth_noise(d, -0.1, 0)
