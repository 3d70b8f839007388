"""Tests of thesislib.octree.modelnet: ModelNet OFF parsing, OctNet-style voxelization,
grid-octrees, the cache, batching and the quaternion helpers (Thesis §4.4.1-§4.4.2)."""
from __future__ import annotations

import hashlib
import json
import re

import numpy as np
import pytest
import torch
import trimesh
from hypothesis import given, settings, strategies as st

from thesislib import data as D
from thesislib.octree import fast
from thesislib.octree import modelnet as M
from thesislib.octree.voxelize import load_mesh

torch.set_num_threads(1)


def _rand_rotation(rng) -> np.ndarray:
    q = rng.normal(size=4)
    return M.quat_to_matrix(q / np.linalg.norm(q))


def _asymmetric_mesh() -> trimesh.Trimesh:
    """A chair-like, asymmetric mesh: a seat, a back and one leg (no symmetry about z)."""
    seat = trimesh.creation.box(extents=(1.0, 0.8, 0.1))
    back = trimesh.creation.box(extents=(1.0, 0.1, 0.9))
    back.apply_translation((0.0, 0.35, 0.5))
    leg = trimesh.creation.cylinder(radius=0.07, height=0.6, sections=11)
    leg.apply_translation((0.37, -0.28, -0.3))
    m = trimesh.util.concatenate([seat, back, leg])
    m.apply_transform(trimesh.transformations.rotation_matrix(0.3, (0, 0, 1)))   # generic in-plane pose
    return m


# ----------------------------------------------------------------------------- registry, split
def test_classes_split_and_records_match_the_archive_table():
    assert M.CLASSES == tuple(sorted(M.CLASSES)) and len(M.CLASSES) == 10
    table = D.modelnet10_members()
    for split, per_class in (("train", 80), ("test", 25)):
        rows = M.shapes(split)
        assert len(rows) == 10 * per_class
        for s in rows:
            assert s.member == f"ModelNet10/{s.cls}/{split}/{s.name}.off"
            assert M.CLASSES[s.label] == s.cls
            assert table[s.member] == (s.size, s.sha256)
        assert [sum(s.cls == c for s in rows) for c in M.CLASSES] == [per_class] * 10
    chairs = M.shapes("test", classes=["chair"])
    assert {s.label for s in chairs} == {M.CLASSES.index("chair")} and len(chairs) == 25
    assert D.modelnet10_archive() == D.DATA_DIR / M.ARCHIVE


def test_archive_members_are_verified_on_read():
    first = M.shapes("test")[0]                      # early in the archive: cheap to stream
    (s, raw), = list(M.read_member([first]))
    assert hashlib.sha256(raw).hexdigest() == first.sha256
    mesh = M.load_off(raw, s.member)
    assert len(mesh.faces) > 0
    forged = M.Shape(first.name, first.cls, first.label, first.member, "0" * 64, first.size)
    with pytest.raises(D.CorruptDataError, match=re.escape(first.member)):
        list(M.read_member([forged]))


# ----------------------------------------------------------------------------- OFF parsing
_CUBE_V = ["0 0 0", "1 0 0", "1 1 0", "0 1 0", "0 0 1", "1 0 1", "1 1 1", "0 1 1"]
_CUBE_F = ["4 0 3 2 1", "4 4 5 6 7", "4 0 1 5 4", "4 1 2 6 5", "4 2 3 7 6", "4 3 0 4 7"]


def _off(header: str, verts=_CUBE_V, faces=_CUBE_F, counts=None) -> bytes:
    counts = counts or f"{len(verts)} {len(faces)} 0"
    head = f"{header}{counts}\n" if header != "OFF\n" else f"OFF\n{counts}\n"
    return (head + "\n".join(verts) + "\n" + "\n".join(faces) + "\n").encode()


def test_fused_header_parses_like_a_separate_header_and_polygons_are_fanned():
    plain = M.load_off(_off("OFF\n"), "plain.off")
    fused = M.load_off(_off("OFF"), "fused.off")          # 'OFF8 6 0' as in ModelNet
    np.testing.assert_array_equal(plain.vertices, fused.vertices)
    np.testing.assert_array_equal(plain.faces, fused.faces)
    assert plain.faces.shape == (12, 3)                   # 6 quads -> 12 triangles
    assert plain.area == pytest.approx(6.0)               # fan triangulation keeps the area
    assert plain.is_watertight and plain.volume == pytest.approx(1.0)
    # a pentagon becomes 3 triangles (0,1,2), (0,2,3), (0,3,4); comments and blank lines are skipped
    pent = ["0 0 0", "2 0 0", "3 1 0", "1 2 0", "-1 1 0"]
    m = M.load_off(b"# a comment\nOFF\n\n5 1 0\n" + "\n".join(pent).encode() + b"\n5 0 1 2 3 4  # face\n")
    np.testing.assert_array_equal(m.faces, [[0, 1, 2], [0, 2, 3], [0, 3, 4]])
    shoelace = 0.5 * abs(sum(x0 * y1 - x1 * y0 for (x0, y0), (x1, y1) in
                             zip([(0, 0), (2, 0), (3, 1), (1, 2), (-1, 1)],
                                 [(2, 0), (3, 1), (1, 2), (-1, 1), (0, 0)])))
    assert m.area == pytest.approx(shoelace)


def test_load_off_agrees_with_trimesh_on_a_raw_modelnet_file():
    path = D.load_mesh_path("bed_0001")
    ours = M.load_off(path)
    theirs = load_mesh(path)                              # trimesh's OFF reader
    np.testing.assert_allclose(ours.vertices, theirs.vertices)
    np.testing.assert_array_equal(ours.faces, theirs.faces)


@pytest.mark.parametrize("raw, problem", [
    (b"", "empty file"),
    (b"PLY\n3 1 0\n", "first line must be 'OFF'"),
    (_off("OFF\n", counts="9 6 0"), "announces 9 vertices"),              # wrong counts
    (_off("OFF\n", counts="8 7 0"), "announces 8 vertices \\+ 7 faces"),
    (_off("OFF\n", verts=_CUBE_V[:-1] + ["0 nan 1"]), "vertex 7 is not finite"),
    (_off("OFF\n", verts=_CUBE_V[:-1] + ["0 inf 1"]), "vertex 7 is not finite"),
    (_off("OFF\n", verts=_CUBE_V[:-1] + ["0 1"]), "3 coordinates"),
    (_off("OFF\n", verts=_CUBE_V[:-1] + ["0 x 1"]), "must hold numbers"),
    (_off("OFF\n", faces=_CUBE_F[:-1] + ["3 0 1 8"]), "face indices must lie in \\[0, 8\\)"),
    (_off("OFF\n", faces=_CUBE_F[:-1] + ["3 0 1"]), "k indices"),
    (_off("OFF\n", faces=_CUBE_F[:-1] + ["2 0 1"]), "k >= 3"),
    (b"OFF\n0 0 0\n", "empty mesh"),
    (b"OFF\n3 0 0\n0 0 0\n1 0 0\n0 1 0\n", "empty mesh"),
    (b"OFF\n", "no counts line"),
    (b"OFF\na b c\n", "counts line must be integers"),
])
def test_broken_off_files_raise_naming_the_file(raw, problem):
    with pytest.raises(ValueError, match=r"broken_0042\.off: .*" + problem):
        M.load_off(raw, "ModelNet10/chair/train/broken_0042.off")


def test_load_off_reads_paths_and_rejects_other_sources(tmp_path):
    f = tmp_path / "cube.off"
    f.write_bytes(_off("OFF"))
    assert M.load_off(f).faces.shape == (12, 3)
    with pytest.raises(ValueError, match=re.escape(str(f))):
        f.write_bytes(b"OFF\n1 1 0\n")
        M.load_off(f)
    with pytest.raises(TypeError, match="bytes or a path"):
        M.load_off(12)


# ----------------------------------------------------------------------------- voxelization
@settings(max_examples=6, deadline=None)
@given(st.integers(0, 2**31 - 1), st.sampled_from([16, 32]))
def test_voxelization_is_invariant_to_scale_and_translation(seed, res):
    rng = np.random.default_rng(seed)
    base = _asymmetric_mesh() if seed % 2 else trimesh.creation.icosphere(subdivisions=2)
    base.apply_transform(np.block([[_rand_rotation(rng), np.zeros((3, 1))], [np.zeros((1, 3)), 1]]))
    moved = base.copy()
    moved.vertices = moved.vertices * rng.uniform(1e-3, 1e3) + rng.uniform(-1e3, 1e3, size=3)
    ref = M.voxelize(base, res)
    np.testing.assert_array_equal(M.voxelize(moved, res), ref)
    assert ref.any()


def test_rotation_argument_equals_rotating_the_vertices():
    rng = np.random.default_rng(3)
    mesh, rot = _asymmetric_mesh(), _rand_rotation(rng)
    turned = mesh.copy()
    turned.vertices = mesh.vertices @ rot.T
    np.testing.assert_array_equal(M.voxelize(mesh, 32, rotation=rot), M.voxelize(turned, 32))
    np.testing.assert_array_equal(M.voxelize(mesh, 32, rotation=M.matrix_to_quat(rot)),
                                  M.voxelize(turned, 32))


@pytest.mark.parametrize("res", [16, 32, 64])
def test_quarter_turns_about_up_axis_are_rot90_of_the_grid(res):
    """Exact: the box is centred and voxels are closed, so the grid has the square's symmetry.

    Grid axes are (D, H, W) = (z, y, x); R_z(pi/2) maps (x, y) -> (-y, x), i.e.
    np.rot90(occ, 1, axes=(2, 1)).
    """
    mesh = _asymmetric_mesh()
    occ = M.voxelize(mesh, res)
    for k in (1, 2, 3):
        turned = M.voxelize(mesh, res, rotation=M.up_rotation(k * np.pi / 2))
        np.testing.assert_array_equal(turned, np.rot90(occ, k, axes=(2, 1)))
    assert not np.array_equal(np.rot90(occ, 1, axes=(2, 1)), occ)      # the test can fail


def test_grid_layout_is_z_y_x_and_padding_is_one_sixteenth():
    box = trimesh.creation.box(extents=(4.0, 2.0, 1.0))              # longest side along x
    occ = M.voxelize(box, 32)
    d, h, w = np.nonzero(occ)
    # x spans R (1 - 1/16) = 30 voxels: faces x = 1 and x = 31, closed voxels -> 0..31
    assert (w.min(), w.max()) == (0, 31)
    assert (h.min(), h.max()) == (16 - 8, 16 + 7)                     # y faces at 16 -/+ 7.5
    assert (d.min(), d.max()) == (16 - 4, 16 + 3)                     # z faces at 16 -/+ 3.75
    occ16 = M.voxelize(box, 16)                                       # faces x = 0.5, 15.5
    assert (np.nonzero(occ16)[2].min(), np.nonzero(occ16)[2].max()) == (0, 15)


def test_pyramid_is_maxpool_of_the_finest_grid_and_equals_direct_voxelization():
    mesh = _asymmetric_mesh()
    pyr = M.voxelize_pyramid(mesh, [8, 16, 32, 64])
    for r in (8, 16, 32, 64):
        np.testing.assert_array_equal(pyr[r], M.voxelize(mesh, r))
    real = M.load_shape(M.shapes("test")[0])
    pyr = M.voxelize_pyramid(real, [16, 32], rotation=M.up_rotation(0.7))
    np.testing.assert_array_equal(pyr[16], M.voxelize(real, 16, rotation=M.up_rotation(0.7)))
    with pytest.raises(ValueError, match="not 64 over a power of 2"):
        M.voxelize_pyramid(mesh, [24, 64])


def test_surface_voxels_of_a_sphere_lie_on_the_sphere():
    """Every occupied voxel's closed box meets the shell between in- and circumradius."""
    sphere = trimesh.creation.icosphere(subdivisions=3)
    res = 32
    occ = M.voxelize(sphere, res)
    half = res * (1 - M.PADDING) / 2                                  # circumradius in voxels
    r_in = half * np.cos(np.arctan(1 / 2.2))                          # well inside the facets
    idx = np.stack(np.meshgrid(*[np.arange(res)] * 3, indexing="ij"), -1).astype(float)
    c = res / 2
    near = np.linalg.norm(np.clip(c, idx, idx + 1) - c, axis=-1)
    far = np.linalg.norm(np.where(c > idx + 0.5, idx, idx + 1) - c, axis=-1)
    assert np.all(near[occ] <= half + 1e-9) and np.all(far[occ] >= r_in)
    assert np.all(occ[(near < r_in) & (far > half)])


def test_octree_holds_the_occupancy_at_the_finest_level():
    mesh = _asymmetric_mesh()
    occ = M.voxelize(mesh, 32)
    o = M.octree(mesh, 32)
    assert o.grid == (1, 4, 4, 4) and o.channels == 1 and o.data.dtype == torch.float32
    np.testing.assert_array_equal(fast.to_dense(o)[0, 0].numpy(), occ.astype(np.float32))
    sizes = fast.leaf_sizes(o)
    assert torch.all(sizes[o.data[:, 0] == 1] == 1)                  # occupied -> finest leaves
    # free space is summarised: a coarse leaf is never split without an occupied voxel inside
    assert o.n_leaves < 0.5 * 32**3
    p = M.preprocess(mesh, 32)
    assert fast.same_structure(p, o) and torch.equal(p.data, o.data)


def test_bad_input_names_the_argument():
    mesh = _asymmetric_mesh()
    for res in (0, 12, 7, True, 16.0):
        with pytest.raises(ValueError, match="resolution: must be a positive multiple of 8"):
            M.voxelize(mesh, res)
    with pytest.raises(ValueError, match="rotation: the matrix is not a rotation"):
        M.voxelize(mesh, 16, rotation=np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(ValueError, match="rotation: needs a 3x3 matrix"):
        M.voxelize(mesh, 16, rotation=np.eye(2))
    with pytest.raises(TypeError, match="mesh: needs a trimesh.Trimesh"):
        M.voxelize(np.zeros((3, 3)), 16)
    bad = mesh.copy()
    bad.vertices[int(bad.faces[0, 0])] = np.nan
    with pytest.raises(ValueError, match="mesh: has non-finite"):
        M.preprocess(bad, 16)
    flat = trimesh.Trimesh(vertices=np.ones((3, 3)), faces=[[0, 1, 2]], process=False)
    with pytest.raises(ValueError, match="mesh: is degenerate"):
        M.voxelize(flat, 16)
    with pytest.raises(ValueError, match="split: must be one of"):
        M.shapes("val")
    with pytest.raises(ValueError, match="classes: \\['sofas'\\] not among"):
        M.shapes("test", classes=["sofas"])


# ----------------------------------------------------------------------------- batching
def test_collate_batches_along_n_like_the_dense_grids():
    rng = np.random.default_rng(0)
    occs = [M.voxelize(_asymmetric_mesh(), 16, rotation=_rand_rotation(rng)) for _ in range(3)]
    octs = [fast.from_occupancy(torch.from_numpy(o[None])) for o in occs]
    batch = M.collate(octs)
    assert batch.grid == (3, 2, 2, 2)
    stacked = fast.from_occupancy(torch.from_numpy(np.stack(occs)))
    assert fast.same_structure(batch, stacked) and torch.equal(batch.data, stacked.data)
    assert torch.equal(batch.prefix_leafs, stacked.prefix_leafs)
    assert torch.equal(fast.to_dense(batch), torch.cat([fast.to_dense(o) for o in octs]))
    batch.validate()
    o2, y = M.collate([(octs[0], 3), (octs[1], 7)])
    assert o2.grid[0] == 2 and y.dtype == torch.int64 and y.tolist() == [3, 7]
    q = torch.tensor([1.0, 0, 0, 0])
    _, yq = M.collate([(octs[0], q), (octs[1], q)])
    assert yq.shape == (2, 4) and yq.dtype == torch.float32
    with pytest.raises(ValueError, match=r"octrees\[1\]: grid"):
        M.collate([octs[0], M.octree(_asymmetric_mesh(), 8)])
    with pytest.raises(TypeError, match="batch: needs"):
        M.collate([])


# ----------------------------------------------------------------------------- cache, dataset
FEW = ["bathtub_0107", "bathtub_0108", "bathtub_0116", "bathtub_0126"]     # small, early in the archive


def test_cache_returns_bit_identical_octrees_and_builds_nothing_twice(tmp_path):
    ds1 = M.ModelNetOctrees("test", 16, names=FEW, cache=M.OctreeCache(tmp_path, shipped=False), progress=False)
    assert ds1.built == 4 == len(ds1)
    items1 = [ds1[i] for i in range(len(ds1))]
    ds2 = M.ModelNetOctrees("test", 16, names=FEW, cache=M.OctreeCache(tmp_path, shipped=False), progress=False)
    items2 = [ds2[i] for i in range(len(ds2))]
    assert ds2.built == 0 and ds2.cache.builds == 0 and ds2.cache.hits == 4
    for (a, la), (b, lb) in zip(items1, items2):
        assert la == lb == 0
        assert torch.equal(a.trees, b.trees) and torch.equal(a.data, b.data) and a.grid == b.grid
        assert torch.equal(a.prefix_leafs, b.prefix_leafs)
    fresh = M.octree(M.load_shape(ds1.shapes[0]), 16)
    assert fast.same_structure(fresh, items2[0][0]) and torch.equal(fresh.data, items2[0][0].data)
    assert not list(tmp_path.rglob(".tmp-*"))                       # atomic writes leave nothing
    # a damaged entry is rebuilt, not trusted
    key = ds2.cache.key(ds1.shapes[0].sha256, 16)
    ds2.cache.file(key).write_bytes(b"garbage")
    again = ds2.cache.get(ds1.shapes[0].sha256, 16, None,
                          lambda: M.octree(M.load_shape(ds1.shapes[0]), 16))
    assert ds2.cache.builds == 1 and torch.equal(again.data, fresh.data)
    loader = torch.utils.data.DataLoader(ds2, batch_size=4, collate_fn=M.collate)
    ob, yb = next(iter(loader))
    assert ob.grid == (4, 2, 2, 2) and yb.tolist() == [0, 0, 0, 0]


def test_cache_keys_separate_parameters(tmp_path):
    c = M.OctreeCache(tmp_path)
    sha = "a" * 64
    keys = {c.key(sha, 16), c.key(sha, 32), c.key(sha, 16, M.up_rotation(0.5)),
            c.key("b" * 64, 16), c.key(sha, 16, padding=0.1)}
    assert len(keys) == 5 and c.key(sha, 16, np.eye(3)) == c.key(sha, 16)
    with pytest.raises(ValueError, match="mesh_sha256"):
        c.key("xyz", 16)


def test_default_cache_dir_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("THESISLIB_CACHE", str(tmp_path))
    assert M.default_cache_dir() == tmp_path
    monkeypatch.delenv("THESISLIB_CACHE")
    assert M.default_cache_dir().parts[-3:] == (".cache", "thesislib", "modelnet")


def test_rotation_augmentation_items(tmp_path):
    ds = M.ModelNetOctrees("test", 16, rotations=4, names=FEW[:2], cache=tmp_path, progress=False)
    assert len(ds) == 8 and [ds[i][1] for i in range(8)] == [0] * 8
    o0, _ = ds[0]
    o1, _ = ds[1]                                                     # R_z(pi / 2) of shape 0
    d0, d1 = fast.to_dense(o0)[0, 0].numpy(), fast.to_dense(o1)[0, 0].numpy()
    np.testing.assert_array_equal(d1, np.rot90(d0, 1, axes=(2, 1)))


def test_orientation_items_are_seeded_unit_quaternions_within_15_degrees(tmp_path):
    assert M.ORIENTATION_CLASSES == ("chair",)            # the default class of §4.4.2
    kw = dict(n_orientations=10, cache=tmp_path, progress=False, classes=["bathtub"], names=FEW[:2])
    ds = M.ModelNetOctrees("test", 8, orientation=True, seed=5, **kw)
    assert len(ds) == 20
    q = ds.targets()
    assert q.shape == (20, 4) and q.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1, atol=1e-6)
    assert np.all(q[:, 0] > 0)
    # within +-15 degrees per axis: the rotation angle is at most that of (15, 15, 15) degrees
    bound = M.angular_error(M.quat_from_euler([15, 15, 15], degrees=True), [1, 0, 0, 0], degrees=True)
    assert np.all(M.angular_error(q, [1, 0, 0, 0], degrees=True) <= bound + 1e-4)
    again = M.ModelNetOctrees("test", 8, orientation=True, seed=5, **kw)
    assert again.built == 0 and np.array_equal(again.targets(), q)
    other = M._items(ds.shapes, "test", None, True, seed=6)
    assert not np.allclose(np.stack([it.target for it in other]), q)
    o, t = ds[3]
    assert torch.equal(t, torch.from_numpy(q[3]))
    direct = M.octree(M.load_shape(ds.items[3].shape), 8, rotation=M.quat_to_matrix(q[3]))
    assert fast.same_structure(o, direct) and torch.equal(o.data, direct.data)
    with pytest.raises(ValueError, match="rotations: must be None with orientation"):
        M.ModelNetOctrees("test", 8, rotations=10, orientation=True, cache=tmp_path)


def test_folder_tree_of_the_official_layout(tmp_path):
    root = tmp_path / "ModelNet2"
    for cls, n in (("lamp", 2), ("cup", 1)):
        for split in ("train", "test"):
            (root / cls / split).mkdir(parents=True)
            for i in range(n):
                (root / cls / split / f"{cls}_{i + 1:04d}.off").write_bytes(
                    _off("OFF", verts=[f"{x + i} {y} {z * (2 + i)}" for x, y, z in
                                       (map(int, v.split()) for v in _CUBE_V)]))
    rows = M.shapes("train", root=root)
    assert [(s.cls, s.label, s.name) for s in rows] == [("cup", 0, "cup_0001"), ("lamp", 1, "lamp_0001"),
                                                        ("lamp", 1, "lamp_0002")]
    assert all(not s.in_archive for s in rows)
    ds = M.ModelNetOctrees("test", 16, root=root, cache=tmp_path / "c", progress=False)
    assert ds.classes == ("cup", "lamp") and [ds[i][1] for i in range(3)] == [0, 1, 1]
    with pytest.raises(ValueError, match="no <class>/<split>/ folders"):
        M.shapes("train", root=tmp_path / "c")


def test_command_line_build_is_resumable(tmp_path, capsys):
    args = ["build", "--res", "8", "16", "--split", "test", "--classes", "bathtub", "--names", *FEW,
            "--cache", str(tmp_path), "--no-shipped"]
    assert M.main(args) == 0
    assert "built 8 octrees" in capsys.readouterr().out
    assert M.main(args) == 0
    assert "built 0 octrees" in capsys.readouterr().out
    ds = M.ModelNetOctrees("test", 16, names=FEW, cache=tmp_path, progress=False)
    assert ds.built == 0


# ----------------------------------------------------------------------------- shipped pack
def test_shipped_pack_holds_exactly_the_current_keys_of_the_pack_sets():
    """A voxelization change (CODE_VERSION) or a changed item list makes the pack stale: rebuild it
    with ``python -m thesislib.octree.modelnet pack`` and update its manifest row."""
    pack = M._shipped_pack()
    cache = M.OctreeCache(shipped=False)
    want = {cache.key(s.sha256, r, rot) for s, rot, r in M.pack_items()}
    assert len(pack) == len(want) and all(k in pack for k in want)
    with np.load(D.path(M.PACK)) as z:
        meta = json.loads(z["meta"].item())
        assert meta["code_version"] == M.CODE_VERSION and meta["padding"] == M.PADDING
        assert sorted(z.files) == sorted([f"{a}_{r}" for r in (8, 16, 32) for a in ("keys", "bits")] + ["meta"])


def test_shipped_pack_equals_fresh_voxelization_on_samples():
    cache = M.OctreeCache(shipped=False)
    pack = M._shipped_pack()
    items = [(s, rot, r) for s, rot, r in M.pack_items()]
    picks = [items[0], items[800], items[800 + 249]]                       # cls 8^3: first train/test bathtubs
    ori16 = [it for it in items if it[2] == 16 and it[1] is not None]
    picks += [ori16[0], ori16[9], ori16[800]]                                # orientation: rotated chairs
    picks += [it for it in items if it[2] == 32][:1] + [it for it in items if it[2] == 32][250:251]
    meshes = {s.member: M.load_off(raw, s.member) for s, raw in M.read_member([p[0] for p in picks])}
    for s, rot, r in picks:
        occ = pack.occupancy(cache.key(s.sha256, r, rot))
        np.testing.assert_array_equal(occ, M.voxelize(meshes[s.member], r, rot), err_msg=f"{s.name} {r}^3")


def test_empty_cache_reads_the_pack_and_builds_nothing(tmp_path):
    ds = M.ModelNetOctrees("test", 8, names=FEW, cache=tmp_path, progress=False)
    assert ds.built == 0 and len(ds) == 4
    o, y = ds[1]
    assert ds.cache.shipped_hits == 1 and ds.cache.hits == 0 and y == 0
    own = M.ModelNetOctrees("test", 8, names=FEW[1:2], cache=M.OctreeCache(tmp_path / "own", shipped=False),
                            progress=False)
    assert own.built == 1
    b = own[0][0]
    assert fast.same_structure(o, b) and torch.equal(o.data, b.data)
    assert not list(tmp_path.glob("??/*.npz"))                    # the pack is read, not copied
    # what the pack lacks is still built (16^3 classification is not among PACK_SETS)
    assert M.ModelNetOctrees("test", 16, names=FEW, cache=tmp_path / "x", progress=False).built == 4
    with pytest.raises(TypeError, match="shipped: needs a bool"):
        M.OctreeCache(tmp_path, shipped="yes")


def test_write_pack_reproduces_the_shipped_rows_byte_for_byte(tmp_path):
    sets = [("classification", "test", 8)]
    pack, cache = M._shipped_pack(), M.OctreeCache(tmp_path / "c", shipped=False)
    for s, rot, r in M.pack_items(sets):                                     # the cache, filled from the pack
        key = cache.key(s.sha256, r, rot)
        cache.store(key, M._to_octree(pack.occupancy(key)))
    assert M.write_pack(tmp_path / "a.npz", sets, cache=cache, progress=False) == {8: 250}
    M.write_pack(tmp_path / "b.npz", sets, cache=cache, progress=False)
    assert (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes()   # fixed zip dates
    with np.load(tmp_path / "a.npz") as z, np.load(D.path(M.PACK)) as ref:
        rows = {k: i for i, k in enumerate(ref["keys_8"])}
        assert [f for f in z.files if f != "meta"] == ["keys_8", "bits_8"]
        np.testing.assert_array_equal(z["bits_8"], ref["bits_8"][[rows[k] for k in z["keys_8"]]])
    assert cache.builds == 0
    with pytest.raises(ValueError, match="task must be"):
        M.pack_items([("segmentation", "test", 8)])
    with pytest.raises(ValueError, match="split"):
        M.pack_items([("classification", "val", 8)])


# ----------------------------------------------------------------------------- quaternions
def _rx(a):
    return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])


def _ry(a):
    return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])


@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(-np.pi, np.pi), min_size=3, max_size=3),
       st.lists(st.floats(-np.pi, np.pi), min_size=3, max_size=3))
def test_quaternion_identities(e1, e2):
    q1, q2 = M.quat_from_euler(e1), M.quat_from_euler(e2)
    r1, r2 = M.quat_to_matrix(q1), M.quat_to_matrix(q2)
    # Euler convention: R = Rz(g) Ry(b) Rx(a)
    np.testing.assert_allclose(r1, M.up_rotation(e1[2]) @ _ry(e1[1]) @ _rx(e1[0]), atol=1e-12)
    np.testing.assert_allclose(r1 @ r1.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r1) == pytest.approx(1.0)
    np.testing.assert_allclose(M.quat_to_matrix(-q1), r1, atol=1e-12)              # q and -q
    np.testing.assert_allclose(M.quat_to_matrix(M.quat_multiply(q1, q2)), r1 @ r2, atol=1e-12)
    np.testing.assert_allclose(M.quat_multiply(q1, M.quat_conjugate(q1)), [1, 0, 0, 0], atol=1e-12)
    back = M.matrix_to_quat(r1)
    assert np.allclose(back, q1, atol=1e-9) or np.allclose(back, -q1, atol=1e-9)
    # angular error: symmetric, sign-blind, and the angle of the relative rotation
    phi = M.angular_error(q1, q2)
    assert phi == pytest.approx(M.angular_error(q2, q1), abs=1e-9)
    assert phi == pytest.approx(M.angular_error(-q1, q2), abs=1e-9)
    rel = r1.T @ r2
    angle = np.arccos(np.clip((np.trace(rel) - 1) / 2, -1, 1))
    assert phi == pytest.approx(angle, abs=1e-6)


def test_angular_error_of_known_rotations_numpy_and_torch():
    ident = np.array([1.0, 0, 0, 0])
    for axis in np.eye(3):
        for deg in (0.0, 10.0, 90.0, 179.0):
            q = np.concatenate([[np.cos(np.radians(deg) / 2)], np.sin(np.radians(deg) / 2) * axis])
            assert M.angular_error(ident, q, degrees=True) == pytest.approx(deg, abs=1e-5)
    assert M.angular_error(ident, [0.0, 0, 0, 1]) == pytest.approx(np.pi)           # half turn
    assert M.angular_error([2.0, 0, 0, 0], ident) == pytest.approx(0.0)             # normalised
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(5, 4)), rng.normal(size=(5, 4))
    t = M.angular_error(torch.tensor(a, requires_grad=True), torch.tensor(b))
    np.testing.assert_allclose(t.detach().numpy(), M.angular_error(a, b), atol=1e-12)
    assert M.angular_error(a, b).shape == (5,)
    with pytest.raises(ValueError, match="q1: needs shape"):
        M.angular_error(np.zeros(3), ident)
    with pytest.raises(ValueError, match="rot: needs a 3x3 rotation"):
        M.matrix_to_quat(2 * np.eye(3))


def test_up_rotations_are_uniform_and_exact_at_quarter_turns():
    rots = M.rotations_about_up(10)
    assert len(rots) == 10 and np.array_equal(rots[0], np.eye(3))
    angles = [np.arctan2(r[1, 0], r[0, 0]) % (2 * np.pi) for r in rots]
    np.testing.assert_allclose(np.diff(angles), 2 * np.pi / 10, atol=1e-12)
    assert all(np.array_equal(r[2], [0, 0, 1]) for r in rots)                       # z is up
    np.testing.assert_array_equal(M.up_rotation(np.pi / 2), [[0, -1, 0], [1, 0, 0], [0, 0, 1]])
    with pytest.raises(ValueError, match="rotations: must be a positive int"):
        M.rotations_about_up(0)


# ----------------------------------------------------------------------------- grids that do not fit, point clouds
def test_unnormalized_meshes_must_fit_the_grid():
    from thesislib.octree.voxelize import voxelize_triangles

    mesh = _asymmetric_mesh()
    mesh.vertices = (mesh.vertices - mesh.vertices.min(0)) * 7 + 0.3          # inside [0, 16]^3
    tris = np.asarray(mesh.vertices)[np.asarray(mesh.faces)]
    want = voxelize_triangles(tris, 16, closed=True).transpose(2, 1, 0)
    np.testing.assert_array_equal(M.voxelize(mesh, 16, normalize=False), want)
    mesh.vertices = mesh.vertices + [0, 0, 9.0]
    with pytest.raises(ValueError, match=r"mesh: does not fit the grid: .* not inside \[0, 16\]\^3"):
        M.voxelize(mesh, 16, normalize=False)


def test_point_cloud_octree_averages_features_per_voxel():
    rng = np.random.default_rng(1)
    pts = rng.uniform(0, 16, size=(400, 3))
    pts[:50] = pts[50:100] + rng.uniform(-0.01, 0.01, size=(50, 3))          # shared voxels
    pts = np.clip(pts, 0, 15.999)
    feats = rng.normal(size=(400, 2))
    o = M.point_cloud_octree(pts, feats, 16, normalize=False)
    dense = fast.to_dense(o)[0].numpy()                                      # (C, D, H, W)
    vox = np.floor(pts).astype(int)[:, ::-1]                                 # (d, h, w) = (z, y, x)
    sums = np.zeros((2, 16, 16, 16))
    counts = np.zeros((16, 16, 16))
    np.add.at(counts, tuple(vox.T), 1)
    for c in range(2):
        np.add.at(sums[c], tuple(vox.T), feats[:, c])
    want = np.where(counts > 0, sums / np.maximum(counts, 1), 0)
    np.testing.assert_allclose(dense, want, atol=1e-12)
    # normalised: the same as the cloud scaled into the grid by hand
    scaled = M.point_cloud_octree(pts * 3.0 - 7.0, feats, 16)
    assert scaled.grid == (1, 2, 2, 2) and torch.isfinite(scaled.data).all()


@pytest.mark.parametrize("points, features, kw, message", [
    (np.array([[0.0, 1, 2], [np.nan, 1, 1]]), None, {}, r"points: 1 points are not finite, e.g. point 1"),
    (np.array([[0.0, 1, 2], [20.0, 1, 1]]), None, {"normalize": False},
     r"points: 1 points lie outside the grid \[0, 16\)\^3, e.g. point 1"),
    (np.array([[0.0, 1, 2], [-0.5, 1, 1]]), None, {"normalize": False}, r"outside the grid"),
    (np.zeros((4, 2)), None, {}, r"points: needs shape \(P, 3\)"),
    (np.zeros((0, 3)), None, {}, r"points: needs shape \(P, 3\) with P >= 1"),
    (np.ones((3, 3)), None, {}, r"points: all points coincide"),
    (np.eye(3), np.ones((2, 1)), {}, r"features: needs shape \(3, C\)"),
    (np.eye(3), np.array([[1.0], [np.inf], [0]]), {}, r"features: contains NaN or inf"),
    (np.eye(3), None, {"resolution": 20}, r"resolution: must be a positive multiple of 8"),
])
def test_point_cloud_bad_input_names_the_argument(points, features, kw, message):
    kw = {"resolution": 16, **kw}
    with pytest.raises(ValueError, match=message):
        M.point_cloud_octree(points, features, **kw)
