"""Tests of the segmentation U-net (models.SegmentationUNet, leaf lookup) and train_segmentation (§4.4.3)."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from thesislib.octree import facades, fast, models
from thesislib.octree import nn as onn
from thesislib.octree import train_segmentation as T


def _sparse_octree(seed=0, r=32, n=300, c=3, batch=1):
    g = torch.Generator().manual_seed(seed)
    obs = []
    for b in range(batch):
        p = torch.rand(n, 3, generator=g, dtype=torch.float64) * r
        obs.append(fast.from_points(p, torch.randn(n, c, generator=g, dtype=torch.float64), (r // 8,) * 3))
    from thesislib.octree import modelnet

    return modelnet.batch_octrees(obs) if batch > 1 else obs[0]


# ----------------------------------------------------------------------------- U-net and its twin
def test_unet_equals_dense_twin_on_all_finest_octree():
    torch.manual_seed(0)
    m = models.SegmentationUNet(5, 4, widths=(4, 6, 8)).double()
    t = models.dense_twin(m)
    assert isinstance(t, models.SegmentationUNet) and not t.octree
    assert list(m.state_dict()) == list(t.state_dict())
    x = torch.randn(2, 5, 32, 32, 32, dtype=torch.float64)
    o = fast.from_dense(x)
    assert o.n_leaves == 2 * 32 ** 3                                     # every voxel a leaf
    out_o = m(o)
    assert torch.equal(out_o.trees, o.trees)                              # guided unpooling: the input's structure
    ref = t(x.clone().requires_grad_(True))
    assert torch.allclose(fast.to_dense(out_o), ref, atol=1e-10)
    # the same gradients w.r.t. the shared parameters
    w = torch.randn_like(ref)
    (onn.OctToDense()(m(o)) * w).sum().backward()
    (t(x) * w).sum().backward()
    for (na, pa), (nb, pb) in zip(m.named_parameters(), t.named_parameters()):
        assert na == nb and torch.allclose(pa.grad, pb.grad, atol=1e-8), na
    m.eval(), t.eval()
    assert torch.allclose(fast.to_dense(m(o)), t(x), atol=1e-10)


def test_state_dict_round_trip_between_twins():
    a = models.SegmentationUNet()
    b = models.SegmentationUNet(octree=False)
    b.load_state_dict(a.state_dict())
    for k, v in a.state_dict().items():
        assert torch.equal(v, b.state_dict()[k])
    assert models.parameter_count(a) == models.parameter_count(b)
    assert models.dense_twin(models.dense_twin(a)).octree


def test_unet_on_sparse_octree_keeps_structure_and_gradients():
    o = _sparse_octree(1, 32, 400, 8, batch=2).with_data(_sparse_octree(1, 32, 400, 8, batch=2).data.float())
    m = models.SegmentationUNet(8, 6)
    z = m(o)
    assert torch.equal(z.trees, o.trees) and z.channels == 6 and z.grid == o.grid
    z.data.sum().backward()
    assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in m.parameters())


def test_unet_bad_input():
    m = models.SegmentationUNet(8, 6)
    with pytest.raises(ValueError, match="x"):
        m(_sparse_octree(0, 32, 50, 3).with_data(torch.zeros(_sparse_octree(0, 32, 50, 3).n_leaves, 3)))
    with pytest.raises(ValueError, match="divisible"):
        m(_sparse_octree(0, 16, 50, 8).with_data(torch.zeros(_sparse_octree(0, 16, 50, 8).n_leaves, 8)))
    with pytest.raises(TypeError, match="GridOctree"):
        m(torch.zeros(1, 8, 32, 32, 32))
    with pytest.raises(ValueError, match="shape"):
        models.dense_twin(m)(torch.zeros(1, 3, 32, 32, 32))
    with pytest.raises(ValueError, match="widths"):
        models.SegmentationUNet(widths=())
    with pytest.raises(ValueError, match="n_classes"):
        models.SegmentationUNet(n_classes=0)


# ----------------------------------------------------------------------------- leaf lookup
def test_leaf_lookup_equals_dense_gather():
    o = _sparse_octree(2, 32, 500, 4, batch=3)
    g = torch.Generator().manual_seed(5)
    coords = torch.cat([torch.randint(0, 3, (2000, 1), generator=g), torch.randint(0, 32, (2000, 3), generator=g)], 1)
    dense = fast.to_dense(o)
    ref = dense[coords[:, 0], :, coords[:, 1], coords[:, 2], coords[:, 3]]
    assert torch.equal(models.leaf_lookup(o, coords), ref)
    assert torch.equal(models.leaf_lookup(dense, coords), ref)
    # rows: the data row whose leaf holds the voxel (index octree, densified)
    idx = fast.to_dense(o.with_data(torch.arange(o.n_leaves, dtype=torch.float64)[:, None]))
    rows = models.leaf_rows(o, coords)
    assert torch.equal(rows, idx[coords[:, 0], 0, coords[:, 1], coords[:, 2], coords[:, 3]].long())
    # (P, 3) means sample 0
    c3 = coords[coords[:, 0] == 0][:, 1:]
    assert torch.equal(models.leaf_lookup(o, c3), dense[0, :, c3[:, 0], c3[:, 1], c3[:, 2]].T)


def test_leaf_lookup_gradient_is_a_scatter():
    o = _sparse_octree(3, 32, 200, 2)
    d = o.data.clone().requires_grad_(True)
    coords = torch.randint(0, 32, (300, 3), generator=torch.Generator().manual_seed(1))
    models.leaf_lookup(o.with_data(d), coords).sum().backward()
    rows = models.leaf_rows(o, coords)
    expect = torch.bincount(rows, minlength=o.n_leaves).to(d.dtype)[:, None].expand(-1, 2)
    assert torch.equal(d.grad, expect)


def test_leaf_lookup_bad_input():
    o = _sparse_octree(0, 32, 50, 2)
    with pytest.raises(ValueError, match="outside"):
        models.leaf_lookup(o, torch.tensor([[0, 0, 32, 0]]))
    with pytest.raises(ValueError, match="outside"):
        models.leaf_lookup(o, torch.tensor([[1, 0, 0, 0]]))
    with pytest.raises(ValueError, match="integer"):
        models.leaf_lookup(o, torch.zeros(3, 3))
    with pytest.raises(TypeError, match="out"):
        models.leaf_lookup(np.zeros((3, 3)), torch.zeros(3, 3, dtype=torch.long))


# ----------------------------------------------------------------------------- data
def test_facade_sample_averages_point_features_per_voxel():
    f = facades.facade(0, 3000)
    s = T.facade_sample(f, 32)
    feats = np.concatenate([np.ones((len(f), 1)), f.features()], 1)
    keys = s.voxels.numpy()
    uniq, inv = np.unique(keys, axis=0, return_inverse=True)
    mean = np.zeros((len(uniq), feats.shape[1]))
    np.add.at(mean, inv.ravel(), feats)
    mean /= np.bincount(inv.ravel())[:, None]
    got = models.leaf_lookup(s.octree, torch.from_numpy(uniq)).double().numpy()
    assert np.allclose(got, mean, atol=1e-5)
    # occupied voxels are finest leaves; every other leaf is empty (all-zero features, occupancy 0)
    assert int((s.octree.data[:, 0] > 0).sum()) == len(uniq)
    assert (fast.leaf_sizes(s.octree)[models.leaf_rows(s.octree, torch.from_numpy(uniq))] == 1).all()
    assert s.octree.grid == (1, 4, 4, 4) and s.octree.channels == T.IN_CHANNELS


def test_grid_coordinates_fit_and_keep_the_aspect():
    f = facades.facade(1, 2000)
    g = T.grid_coordinates(f.points, 64)
    assert g.min() >= 0 and g.max() < 64
    ext = np.ptp(g, 0)
    assert np.isclose(ext.max(), 64 * 15 / 16)
    assert np.allclose(ext / ext.max(), np.ptp(f.points, 0) / np.ptp(f.points, 0).max())
    with pytest.raises(ValueError, match="points"):
        T.grid_coordinates(np.full((3, 3), np.nan), 32)
    with pytest.raises(ValueError, match="resolution"):
        T.grid_coordinates(f.points, 20)


def test_voxel_majority_matches_brute_force():
    rng = np.random.default_rng(0)
    coords = torch.from_numpy(rng.integers(0, 3, (500, 4)))
    labels = torch.from_numpy(rng.integers(0, 6, 500))
    vox, lab, inv = T.voxel_majority(coords, labels, 6)
    assert torch.equal(vox[inv], coords)
    for v, l in zip(vox.tolist(), lab.tolist()):
        sel = (coords == torch.tensor(v)).all(1)
        counts = np.bincount(labels[sel].numpy(), minlength=6)
        assert l == int(np.flatnonzero(counts == counts.max())[0])
    with pytest.raises(ValueError, match="labels"):
        T.voxel_majority(coords, labels + 6, 6)


# ----------------------------------------------------------------------------- loss and metrics
def test_voxel_loss_is_mean_cross_entropy_over_occupied_voxels():
    b = T.collate([T.facade_sample(facades.facade(s, 1500), 32) for s in (0, 1)])
    torch.manual_seed(0)
    z = b.octree.with_data(torch.randn(b.octree.n_leaves, 6, requires_grad=True))
    loss = T.voxel_loss(z, b.voxels, b.voxel_labels)
    dense = fast.to_dense(z)
    v = b.voxels
    ref = F.cross_entropy(dense[v[:, 0], :, v[:, 1], v[:, 2], v[:, 3]], b.voxel_labels)
    assert torch.allclose(loss, ref)
    loss.backward()
    empty = z.data.new_ones(z.n_leaves, dtype=torch.bool)
    empty[models.leaf_rows(b.octree, v)] = False
    assert empty.any() and (z.data.grad[empty] == 0).all()                # empty cells do not contribute


def test_confusion_and_metrics_against_definitions():
    rng = np.random.default_rng(3)
    t = rng.integers(0, 5, 4000)
    p = np.where(rng.random(4000) < 0.6, t, rng.integers(0, 5, 4000))
    conf = T.confusion_matrix(p, t, 5)
    m = T.segmentation_metrics(conf)
    assert np.isclose(m["overall"], (p == t).mean())
    acc = [((p == k) & (t == k)).sum() / (t == k).sum() for k in range(5)]
    iou = [((p == k) & (t == k)).sum() / ((p == k) | (t == k)).sum() for k in range(5)]
    assert np.allclose(m["class_accuracy"], acc) and np.isclose(m["average"], np.mean(acc))
    assert np.allclose(m["class_iou"], iou) and np.isclose(m["iou"], np.mean(iou))
    assert all(u <= a for u, a in zip(m["class_iou"], m["class_accuracy"]))
    perfect = T.segmentation_metrics(T.confusion_matrix(t, t, 5))
    assert perfect["overall"] == perfect["average"] == perfect["iou"] == 1.0
    # a class absent from truth and prediction has no IoU and is left out of the means
    m2 = T.segmentation_metrics(T.confusion_matrix(np.array([0, 1, 1]), np.array([0, 1, 0]), 3))
    assert m2["class_iou"][2] is None and np.isclose(m2["iou"], (0.5 + 0.5) / 2)
    with pytest.raises(ValueError, match="pred"):
        T.confusion_matrix(np.array([0, 7]), np.array([0, 1]), 3)
    with pytest.raises(ValueError, match="shape"):
        T.confusion_matrix(np.array([0]), np.array([0, 1]), 3)
    with pytest.raises(ValueError, match="conf"):
        T.segmentation_metrics(np.zeros((3, 2)))


def test_predict_points_is_the_back_projection_of_voxel_labels():
    f = facades.facade(2, 2000)
    s = T.facade_sample(f, 32)
    torch.manual_seed(1)
    m = models.SegmentationUNet(T.IN_CHANNELS, T.N_CLASSES, widths=(4, 4, 4))
    pred = T.predict_points(m, s)
    m.eval()
    with torch.no_grad():
        z = fast.to_dense(m(s.octree))
    v = s.voxels
    assert np.array_equal(pred, z[0, :, v[:, 0], v[:, 1], v[:, 2]].argmax(0).numpy())


# ----------------------------------------------------------------------------- training loop
def _cfg(**kw):
    base = dict(resolution=32, epochs=2, batch=2, n_train=4, n_test=1, n_points=1500, widths=(4, 4, 4),
                rotate=5.0, ckpt_every=1)
    base.update(kw)
    return T.SegConfig(**base)


def test_training_resumes_to_the_same_weights(tmp_path):
    cfg = _cfg()
    tr, te = T.datasets(cfg)
    full = T.run(cfg, tr, te, tmp_path / "a", tmp_path / "ca", progress=False, log=lambda s: None)
    part = T.run(_cfg(max_steps=3), tr, te, None, tmp_path / "cb", progress=False, log=lambda s: None)
    assert part["interrupted"] and part["steps"] == 3
    res = T.run(cfg, tr, te, tmp_path / "b", tmp_path / "cb", progress=False, log=lambda s: None)
    assert not res["interrupted"] and res["steps"] == full["steps"] == 4
    wa = torch.load(tmp_path / "ca" / f"{cfg.name}.weights.pt", weights_only=True)["state_dict"]
    wb = torch.load(tmp_path / "cb" / f"{cfg.name}.weights.pt", weights_only=True)["state_dict"]
    for k in wa:
        assert torch.equal(wa[k], wb[k]), k
    js = json.loads((tmp_path / "b" / f"{cfg.name}.json").read_text())
    assert js["overall"] == full["overall"] and len(js["history"]) == 2
    assert 0 <= js["iou"] <= js["overall"] <= 1 and len(js["class_iou"]) == 6
    with pytest.raises(ValueError, match="checkpoint"):
        T.run(_cfg(lr=0.5), tr, te, None, tmp_path / "cb", progress=False, log=lambda s: None)


def test_training_lowers_the_loss():
    cfg = _cfg(epochs=1, n_train=2, batch=2, rotate=0.0, widths=(8, 8, 8), lr=1e-2)
    tr, _ = T.datasets(cfg)
    b = T.collate([tr[0], tr[1]])
    torch.manual_seed(0)
    m = models.SegmentationUNet(T.IN_CHANNELS, T.N_CLASSES, cfg.widths)
    opt = torch.optim.Adam(m.parameters(), lr=1e-2)
    losses = []
    for _ in range(15):
        loss = T.voxel_loss(m(b.octree), b.voxels, b.voxel_labels)
        opt.zero_grad(), loss.backward(), opt.step()
        losses.append(float(loss))
    assert losses[-1] < 0.7 * losses[0]


@pytest.mark.parametrize("kw, word", [(dict(resolution=48), "resolution"), (dict(arch="x"), "arch"),
                                      (dict(batch=0), "batch"), (dict(lr=0.0), "lr")])
def test_config_bad_input(kw, word):
    with pytest.raises(ValueError, match=word):
        _cfg(**kw)
