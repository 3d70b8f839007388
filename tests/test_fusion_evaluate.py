"""evaluate_mesh (thesislib.fusion.evaluate) on a sphere, where everything it does has an analytic answer:
the normalised radius, the noisy input depths of Eq. (4.21), the ground-truth TSDF (up to the known
projective bias of a fused TSDF) and the metrics of Eq. (4.22)-(4.24). Bad input is refused before
any rendering; the fusion methods refuse bad depth maps and cameras that see nothing.

To keep the test at about ten seconds the ground truth fuses 20 instead of 80 noise-free views
(``ground_truth``'s ``n_views``; the renders, VolFus and the metrics are the real ones)."""
from __future__ import annotations

import functools

import numpy as np
import pytest
import torch
import trimesh

from thesislib.fusion import encodings as E
from thesislib.fusion import evaluate as EV
from thesislib.fusion import grid as G
from thesislib.fusion import tvl1 as T
from thesislib.fusion import views as V
from thesislib.fusion import volfus as VF

R = 32
RHO = (1 - 2 * G.PADDING) * G.CUBE_SIDE / 2          # radius of any sphere after normalize_mesh


def sphere_tsdf(r: int, radius: float = RHO) -> torch.Tensor:
    """Truncated Euclidean signed distance of a sphere at the origin (positive outside), metres."""
    tau = G.truncation(r)
    return (G.voxel_centers(r).norm(dim=-1) - radius).clamp(-tau, tau)


def ray_sphere_depth(cam, radius: float):
    """z-depth of the first hit of the ray through each pixel centre with the sphere (0: miss), cos incidence."""
    jj, ii = np.meshgrid(np.arange(cam.width), np.arange(cam.height))
    dw = np.stack([(jj - cam.cx) / cam.fx, (ii - cam.cy) / cam.fy, np.ones(jj.shape)], -1) @ cam.rotation
    o = cam.center
    a, b, c = (dw * dw).sum(-1), 2 * dw @ o, o @ o - radius ** 2
    disc = b * b - 4 * a * c
    lam = (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a)
    p = o + lam[..., None] * dw
    cos_inc = np.abs((p * dw).sum(-1)) / (radius * np.linalg.norm(dw, axis=-1))
    return np.where(disc > 0, lam, 0.0), disc > 0, cos_inc


def test_evaluate_mesh_on_a_sphere_in_any_pose_and_scale(monkeypatch):
    monkeypatch.setattr(EV, "ground_truth", functools.partial(EV.ground_truth, n_views=20))
    mesh = trimesh.creation.icosphere(subdivisions=4, radius=1.0)
    mesh.apply_scale(7.5)
    mesh.apply_translation([10.0, -3.0, 2.0])
    seen = {}

    def exact_sphere(depths, cameras, resolution):
        seen.update(depths=np.array(depths), cameras=list(cameras), resolution=resolution)
        return sphere_tsdf(resolution)

    monkeypatch.setitem(EV.METHODS, "exact-sphere", exact_sphere)
    out = EV.evaluate_mesh(mesh, "exact-sphere", resolution=R, n_views=4, sigma=0.02, seed=5, return_tsdf=True)

    # inputs: the seeded 4 of the 80 views at 640 x 480, depths of the normalised sphere times (1 + N(0, sigma^2))
    assert out["views"] == V.input_view_indices(4, 5).tolist() and seen["resolution"] == R
    assert seen["depths"].shape == (4, V.HEIGHT, V.WIDTH)
    all_cams = V.sphere_cameras(V.N_GT_VIEWS)
    rel = []
    for d, cam, k in zip(seen["depths"], seen["cameras"], out["views"]):
        np.testing.assert_allclose(cam.rotation, all_cams[k].rotation)
        exact, hit, cos_inc = ray_sphere_depth(cam, RHO)
        good = hit & (d > 0) & (cos_inc > 0.3)
        assert ((d > 0) != hit).sum() <= 0.02 * hit.sum()          # silhouette pixels only
        rel.append(d[good] / exact[good] - 1.0)
    rel = np.concatenate(rel)
    assert rel.std() == pytest.approx(0.02, rel=0.05)              # Eq. (4.21); faceting adds < 1e-3
    assert abs(rel.mean()) < 2e-3

    # ground truth: the fused TSDF of the sphere of radius RHO
    f, t = out["tsdf"], out["gt"]
    assert torch.equal(f, sphere_tsdf(R).double()) and t.shape == (R, R, R)
    s, tau = G.voxel_size(R), G.truncation(R)
    assert float(t.abs().max()) <= tau + 1e-9
    ball = 4 / 3 * np.pi * (RHO / s) ** 3                          # 11494 voxels
    assert abs(int((t <= 0).sum()) - ball) < 0.01 * ball
    occ_t, occ_f = (t <= 0).numpy(), (f <= 0).numpy()
    assert (occ_t & occ_f).sum() / (occ_t | occ_f).sum() > 0.98
    # a fused TSDF measures distance along the viewing rays, >= the Euclidean distance off the normal:
    # |t| >= |f| on most of the truncation band, and the mean error stays below a voxel
    band = (f.abs() < tau - 1e-9)
    assert float(((t.abs() >= f.abs() - 0.05 * s) & band).sum() / band.sum()) > 0.9
    assert out["mae"] < 0.8 * s * 1000

    # the metrics are Eq. (4.22)-(4.24) of exactly these grids
    e = (f - t).numpy()
    assert out["mae"] == pytest.approx(np.abs(e).mean() * 1000, rel=1e-12)
    assert out["rmse"] == pytest.approx(np.sqrt((e ** 2).mean()) * 1000, rel=1e-12)
    assert out["iou"] == pytest.approx((occ_t & occ_f).sum() / (occ_t | occ_f).sum(), rel=1e-12)
    assert (out["method"], out["n_views"], out["sigma"], out["seed"]) == ("exact-sphere", 4, 0.02, 5)


def test_evaluate_mesh_refuses_bad_arguments_before_rendering(monkeypatch):
    def no_render(*a, **k):
        raise AssertionError("rendered before validating the arguments")

    monkeypatch.setattr(V, "render_depths", no_render)
    box = trimesh.creation.box()
    with pytest.raises(ValueError, match="method"):
        EV.evaluate_mesh(box, "marching-squares")
    with pytest.raises(ValueError, match="resolution"):
        EV.evaluate_mesh(box, "volfus", resolution=30)
    with pytest.raises(ValueError, match="sigma"):
        EV.evaluate_mesh(box, "volfus", sigma=-0.01)
    with pytest.raises(ValueError, match="sigma"):
        EV.evaluate_mesh(box, "volfus", sigma=float("nan"))
    with pytest.raises(ValueError, match="n_views"):
        EV.evaluate_mesh(box, "volfus", n_views=0)
    with pytest.raises(ValueError, match="n_views"):
        EV.evaluate_mesh(box, "volfus", n_views=81)
    with pytest.raises(TypeError, match="mesh"):
        EV.evaluate_mesh("box.off", "volfus")
    with pytest.raises(ValueError, match="rotation"):
        EV.evaluate_mesh(box, "volfus", rotation=np.diag([1.0, 1.0, 0.0]))
    with pytest.raises(TypeError, match="fn"):
        EV.register_method("x", 3)


# ----------------------------------------------------------------------------- bad depth maps and cameras
CAM = V.look_at([0.0, 0.0, 4.0], target=[0.0, 0.0, 0.0], up=[0, 1, 0], fx=30.0, fy=30.0, cx=19.5, cy=14.5,
                width=40, height=30)
FUSE = {"volfus": VF.volfus, "tvl1": functools.partial(T.tvl1, n_iter=2),
        **{f"encode-{e}": functools.partial(E.encode, encoding=e) for e in E.ENCODINGS}}


@pytest.mark.parametrize("method", sorted(FUSE))
@pytest.mark.parametrize("bad,what", [(np.nan, "NaN"), (np.inf, "inf"), (-0.5, "negative")])
def test_fusion_refuses_non_finite_or_negative_depth(method, bad, what):
    d = np.full((1, CAM.height, CAM.width), 3.8, np.float32)
    FUSE[method](d, [CAM], 16)                                     # the good map fuses
    d[0, 3, 4] = bad
    with pytest.raises(ValueError, match=f"depths: contains.*{what}" if what != "inf" else "depths: .*inf"):
        FUSE[method](d, [CAM], 16)


@pytest.mark.parametrize("method", sorted(FUSE))
def test_fusion_refuses_views_that_see_nothing_and_mismatched_cameras(method):
    d = np.full((1, CAM.height, CAM.width), 3.8, np.float32)
    away = V.look_at([0.0, 0.0, 4.0], target=[0.0, 0.0, 9.0], up=[0, 1, 0], fx=30.0, fy=30.0, cx=19.5,
                     cy=14.5, width=40, height=30)
    with pytest.raises(ValueError, match="sees no voxel"):
        FUSE[method](d, [away], 16)
    with pytest.raises(ValueError, match="cameras: needs one camera per depth map"):
        FUSE[method](np.concatenate([d, d]), [CAM], 16)
    with pytest.raises(ValueError, match="resolution"):
        FUSE[method](d, [CAM], 20)


def test_cameras_with_a_non_invertible_or_reflected_pose_are_refused():
    for rot in (np.zeros((3, 3)), np.diag([1.0, 1.0, 0.0]), np.diag([1.0, 1.0, -1.0])):
        with pytest.raises(ValueError, match="rotation"):
            V.Camera(rot, np.zeros(3))
    with pytest.raises(ValueError, match="translation"):
        V.Camera(np.eye(3), np.array([0.0, np.inf, 0.0]))
