"""Input encodings (Eq. 4.19-4.20) from analytic depth maps of a plane and a sphere."""
import numpy as np
import pytest
import torch

from thesislib.fusion import encodings as E
from thesislib.fusion import grid as G
from thesislib.fusion import views as V
from thesislib.octree import fast

R = 16
Z0 = 0.21          # the plane z = Z0 (off the voxel centres)
HEIGHT = 4.0       # camera at (0, 0, HEIGHT) looking down; a wide lens sees every voxel
WIDE = dict(fx=60.0, fy=60.0)


def _plane_view():
    cam = V.look_at([0.0, 0.0, HEIGHT], target=[0.0, 0.0, 0.0], up=[0, 1, 0], **WIDE)
    depth = np.full((cam.height, cam.width), HEIGHT - Z0, np.float32)
    return depth[None], [cam]


def _heights():
    return G.voxel_centers(R)[..., 2]


def test_tsdf_of_a_plane_is_the_truncated_height_above_it():
    depths, cams = _plane_view()
    t, w = E.tsdf(depths, cams, R)
    tau = G.truncation(R)
    delta = _heights() - Z0                            # observed depth - voxel depth
    np.testing.assert_allclose(w.numpy(), (delta > -tau).numpy().astype(float))
    expect = torch.where(delta > -tau, delta.clamp(-tau, tau), torch.full_like(delta, -tau))
    np.testing.assert_allclose(t.numpy(), expect.numpy(), atol=1e-6)   # float32 depth map
    assert (t[_heights() > Z0 + tau] == tau).all() and (t[_heights() < Z0 - tau] == -tau).all()


def test_occupancy_of_a_plane_is_free_above_half_a_voxel():
    depths, cams = _plane_view()
    o = E.occupancy(depths, cams, R)
    s = G.voxel_size(R)
    np.testing.assert_array_equal(o.numpy(), (_heights() - Z0 <= s / 2).numpy().astype(np.float32))


def test_tdf_occupancy_recombines_to_the_tsdf():
    depths, cams = _plane_view()
    x = E.tdf_occupancy(depths, cams, R)
    t, _ = E.tsdf(depths, cams, R)
    assert x.shape == (2, R, R, R)
    agree = (t > 0) == (x[1] == 0)
    np.testing.assert_allclose(((1 - 2 * x[1]) * x[0])[agree].numpy(), t[agree].numpy(), atol=1e-6)
    # disagreement only in the half voxel above the surface (occupied by Eq. 4.19, tsdf > 0)
    assert ((_heights() - Z0)[~agree] <= G.voxel_size(R) / 2 + 1e-12).all()


def test_histogram_keeps_mass_and_mean_of_every_vote_in_two_adjacent_bins():
    depths, cams = _plane_view()
    h = E.tsdf_histogram(depths, cams, R).double()
    c = E.histogram_centers(R)
    tau = G.truncation(R)
    delta = _heights() - Z0
    vote = delta > -tau
    np.testing.assert_allclose(h.sum(0).numpy(), vote.numpy().astype(float), atol=1e-6)
    mean = (h * c.reshape(-1, 1, 1, 1)).sum(0)
    np.testing.assert_allclose(mean[vote].numpy(), delta.clamp(-tau, tau)[vote].numpy(), atol=1e-6)
    nz = (h > 1e-7).sum(0)
    assert nz.max() <= 2
    idx = torch.nonzero(h[:, 3, 8, 8] > 1e-7).flatten()
    assert idx.numel() <= 2 and (idx.numel() < 2 or int(idx[1] - idx[0]) == 1)
    assert c[0] == pytest.approx(-tau) and c[-1] == pytest.approx(tau) and len(c) == 10
    # values beyond the truncation go to the last bin entirely
    far = _heights() > Z0 + tau
    assert torch.allclose(h[-1][far], torch.ones(int(far.sum()), dtype=torch.float64))


def _sphere_depth(cam, rho):
    jj, ii = np.meshgrid(np.arange(cam.width), np.arange(cam.height))
    ray = np.stack([(jj - cam.cx) / cam.fx, (ii - cam.cy) / cam.fy, np.ones(jj.shape)], -1)
    dw = ray @ cam.rotation
    o = cam.center
    a, b, c = (dw * dw).sum(-1), 2 * dw @ o, o @ o - rho ** 2
    disc = b * b - 4 * a * c
    lam = (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a)
    return np.where(disc > 0, lam, 0.0).astype(np.float32)


def test_tsdf_of_a_sphere_from_six_axis_views_has_its_zero_level_at_the_radius():
    rho, r = 0.9, 32
    cams = [V.look_at(e) for e in 4.5 * np.vstack([np.eye(3), -np.eye(3)])]
    depths = np.stack([_sphere_depth(c, rho) for c in cams])
    t, w = E.tsdf(depths, cams, r)
    p = G.voxel_centers(r)
    dist = p.norm(dim=-1) - rho            # signed distance to the sphere, outside positive
    s, tau = G.voxel_size(r), G.truncation(r)
    # along each line of sight delta is the z-distance to the surface: the sign of the distance
    sure = dist.abs() > 0.2 * s
    assert (torch.sign(t[sure]) == torch.sign(dist[sure])).float().mean() > 0.99
    # the zero level set is the sphere (views that see a voxel tangentially vote +tau, Eq. 4.20,
    # which moves values away from 0 but not the crossing by more than a voxel)
    near_zero = t.abs() < 0.5 * s
    assert near_zero.sum() > 100 and (dist[near_zero].abs() < 1.5 * s).all()
    assert (t[dist > 1.5 * tau] == tau).all()
    assert (t[dist < -3 * tau] == -tau).all()     # deep inside: no view votes
    assert (w[dist < -3 * tau] == 0).all()


@pytest.mark.parametrize("encoding", E.ENCODINGS)
def test_encode_octree_is_lossless_and_pools_onto_a_given_structure(encoding):
    depths, cams = _plane_view()
    x = E.encode(depths, cams, R, encoding)
    assert x.shape == (E.CHANNELS[encoding], R, R, R) and x.dtype == torch.float32
    o = E.encode_octree(depths, cams, R, encoding)
    assert o.grid == (1, R // 8, R // 8, R // 8)
    assert torch.equal(fast.to_dense(o)[0], x)
    coarse = fast.structure_from_finest_mask(torch.zeros(1, R, R, R, dtype=torch.bool), E.CHANNELS[encoding])
    p = E.encode_octree(depths, cams, R, encoding, structure=coarse)
    means = x.reshape(x.shape[0], R // 8, 8, R // 8, 8, R // 8, 8).mean(dim=(2, 4, 6))
    assert torch.allclose(fast.to_dense(p)[0][:, ::8, ::8, ::8], means, atol=1e-6)


def test_bad_depth_maps_and_cameras_are_named():
    depths, cams = _plane_view()
    for bad, what in ((np.full_like(depths, np.nan), "NaN"), (-depths, "negative")):
        with pytest.raises(ValueError, match="depths"):
            E.tsdf(bad, cams, R)
    with pytest.raises(ValueError, match="cameras"):
        E.tsdf(np.concatenate([depths, depths]), cams, R)
    away = V.look_at([0, 0, 4.0], target=[0, 0, 8.0], **WIDE)
    with pytest.raises(ValueError, match="sees no voxel"):
        E.tsdf(depths, [away], R)
    with pytest.raises(ValueError, match="encoding"):
        E.encode(depths, cams, R, "sdf")
    with pytest.raises(TypeError, match="Camera"):
        E.tsdf(depths, ["cam"], R)
    small = V.look_at([0, 0, 4.0], width=32, height=24, cx=15.5, cy=11.5)
    with pytest.raises(ValueError, match="image size"):
        E.tsdf(depths, [small], R)
