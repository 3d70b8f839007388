"""Marching-cubes meshes of TSDFs, atomic mesh files, VolFus as a grid-octree."""
import numpy as np
import pytest
import torch
import trimesh

from thesislib.fusion import grid as G
from thesislib.fusion import volfus as VF
from thesislib.fusion import views as V
from thesislib.octree import fast


def _sphere_tsdf(r, rho):
    p = G.voxel_centers(r)
    tau = G.truncation(r)
    return (p.norm(dim=-1) - rho).clamp(-tau, tau)


def test_mesh_of_a_sphere_tsdf_lies_on_the_sphere_with_outward_normals():
    m = VF.extract_mesh(_sphere_tsdf(32, 0.8))
    radii = np.linalg.norm(m.vertices, axis=1)
    assert np.abs(radii - 0.8).max() < 0.02 * 3 / 32 * 10
    assert m.volume > 0                                   # faces oriented outwards
    assert m.volume == pytest.approx(4 / 3 * np.pi * 0.8 ** 3, rel=0.03)
    empty = VF.extract_mesh(torch.full((16, 16, 16), 0.1))
    assert len(empty.faces) == 0


def test_write_mesh_is_atomic_and_round_trips(tmp_path):
    m = VF.extract_mesh(_sphere_tsdf(16, 0.7))
    path = VF.write_mesh(m, tmp_path / "sub" / "s.ply")
    back = trimesh.load(path, process=False)
    np.testing.assert_allclose(back.vertices, m.vertices, atol=1e-6)
    assert [p.name for p in path.parent.iterdir()] == ["s.ply"]
    with pytest.raises(ValueError, match="suffix"):
        VF.write_mesh(m, tmp_path / "s.txt")
    with pytest.raises(ValueError, match="tsdf"):
        VF.extract_mesh(np.zeros((8, 8, 4)))


def test_volfus_octree_is_the_dense_volfus():
    cam = V.look_at([0, 0, 4.0], up=[0, 1, 0], fx=60.0, fy=60.0)
    depths = np.full((1, cam.height, cam.width), 3.9, np.float32)
    dense = VF.volfus(depths, [cam], 16)
    o = VF.volfus_octree(depths, [cam], 16)
    assert torch.allclose(fast.to_dense(o)[0, 0].double(), dense, atol=1e-6)
    assert o.n_leaves < 16 ** 3
