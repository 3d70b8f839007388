"""The 3 m voxel grid of the fusion experiments (thesislib.fusion.grid)."""
import numpy as np
import pytest
import torch
import trimesh

from thesislib.fusion import grid as G


def test_voxel_centres_are_index_order_d_h_w_and_invert_world_to_grid():
    r = 16
    c = G.voxel_centers(r)
    s = 3.0 / r
    assert c.shape == (r, r, r, 3)
    # voxel [d, h, w] = [z, y, x]
    assert torch.allclose(c[2, 5, 7], torch.tensor([-1.5 + 7.5 * s, -1.5 + 5.5 * s, -1.5 + 2.5 * s], dtype=torch.float64))
    g = G.world_to_grid(c.numpy(), r)
    np.testing.assert_allclose(g[..., 0] - 0.5, np.arange(r)[None, None, :] + 0 * g[..., 0], atol=1e-12)
    np.testing.assert_allclose(G.grid_to_world(g, r), c.numpy(), atol=1e-12)
    idx = G.world_to_index(c.numpy(), r)
    d, h, w = np.meshgrid(np.arange(r), np.arange(r), np.arange(r), indexing="ij")
    assert (idx == np.stack([d, h, w], -1)).all()
    assert (G.world_to_index(np.array([[1.6, 0, 0]]), r) == -1).all()


def test_truncation_is_four_voxels_in_metres():
    assert G.voxel_size(64) == pytest.approx(3 / 64)
    assert G.truncation(64) == pytest.approx(4 * 3 / 64)
    assert G.truncation(32) == pytest.approx(2 * G.truncation(64))


@pytest.mark.parametrize("bad", [0, 12, 7.0, True, 2048])
def test_bad_resolution_names_the_argument(bad):
    with pytest.raises(ValueError, match="resolution"):
        G.voxel_size(bad)


def test_normalize_mesh_is_invariant_to_pose_scale_and_fills_the_padded_cube():
    m = trimesh.creation.box(extents=(1.0, 2.0, 0.5))
    a = G.normalize_mesh(m)
    lo, hi = a.vertices.min(0), a.vertices.max(0)
    np.testing.assert_allclose((lo + hi) / 2, 0, atol=1e-12)
    assert (hi - lo).max() == pytest.approx(3.0 * (1 - 2 * G.PADDING))
    moved = m.copy()
    moved.apply_scale(37.0)
    moved.apply_translation([5.0, -3.0, 100.0])
    np.testing.assert_allclose(G.normalize_mesh(moved).vertices, a.vertices, atol=1e-9)
    rz = trimesh.transformations.rotation_matrix(np.pi / 2, [0, 0, 1])[:3, :3]
    b = G.normalize_mesh(m, rotation=rz)
    assert np.ptp(b.vertices, axis=0)[0] == pytest.approx(3.0 * (1 - 2 * G.PADDING))


def test_normalize_mesh_bad_input():
    with pytest.raises(TypeError, match="mesh"):
        G.normalize_mesh(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="padding"):
        G.normalize_mesh(trimesh.creation.box(), padding=0.6)
    with pytest.raises(ValueError, match="rotation"):
        G.normalize_mesh(trimesh.creation.box(), rotation=np.diag([1.0, 1.0, -1.0]))
