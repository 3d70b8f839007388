"""The Fig. 4.13 ResNet (thesislib.octree.models): fixed parameter count, dense twin, shipped weights."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from thesislib.octree import fast, models
from thesislib.octree import nn as onn


def _analytic_count(n_out: int) -> int:
    conv = lambda ci, co: co * ci * 27 + co           # noqa: E731
    bn = lambda c: 2 * c                                # noqa: E731
    unit = lambda c: 2 * (conv(c, c) + bn(c))           # noqa: E731
    total = conv(1, 8) + unit(8)
    for ci, co in ((8, 16), (16, 32), (32, 64)):
        total += conv(ci, co) + unit(co)
    return total + 64 * n_out + n_out


@pytest.mark.parametrize("r", [8, 16, 32, 64, 128, 256])
def test_parameter_count_is_fixed_across_resolutions_and_last_grid_is_8(r):
    sched = models.pool_schedule(r)
    assert r // 2 ** sum(sched) == 8
    for octree in (True, False):
        assert models.parameter_count(models.ShapeResNet(r, octree)) == _analytic_count(10) == 368042
        assert models.parameter_count(models.OrientationResNet(r, octree)) == _analytic_count(4)
    pools = [m for m in models.ShapeResNet(r, False).modules() if isinstance(m, nn.MaxPool3d)]
    assert len(pools) == sum(sched)


@pytest.mark.parametrize("bad", [0, 4, 12, 24, 48, 8.0, True, "32"])
def test_pool_schedule_rejects_resolutions_that_are_not_8_times_a_power_of_two(bad):
    with pytest.raises(ValueError, match="resolution"):
        models.pool_schedule(bad)


def _fully_split(n: int, r: int, seed: int) -> fast.GridOctree:
    x = torch.randn(n, 1, r, r, r, generator=torch.Generator().manual_seed(seed), dtype=torch.float64)
    o = fast.from_dense(x)
    assert o.n_leaves == n * r ** 3       # every voxel a leaf: the octree is exactly the dense tensor
    return o


@pytest.mark.parametrize("cls", [models.ShapeResNet, models.OrientationResNet])
def test_octnet_and_dense_twin_agree_on_the_same_fully_split_input(cls):
    torch.manual_seed(0)
    r = 16 if cls is models.ShapeResNet else 8
    octnet = cls(r, octree=True).double()
    dense = models.dense_twin(octnet)
    assert list(octnet.state_dict()) == list(dense.state_dict())     # same names, one state_dict
    o = _fully_split(2, r, 1)
    data = o.data.clone().requires_grad_()
    x = fast.to_dense(o).requires_grad_()
    y_oct, y_dense = octnet(o.with_data(data)), dense(x)
    torch.testing.assert_close(y_oct, y_dense, rtol=1e-9, atol=1e-10)
    g = torch.randn_like(y_dense)
    (y_oct * g).sum().backward()
    (y_dense * g).sum().backward()
    torch.testing.assert_close(data.grad, fast.ten2oc(x.grad, o, "sum").data)
    for (name, p), q in zip(dense.named_parameters(), octnet.parameters()):
        torch.testing.assert_close(q.grad, p.grad, rtol=1e-8, atol=1e-10, msg=name)
    for name, buf in dense.named_buffers():                          # BN running statistics
        torch.testing.assert_close(octnet.get_buffer(name), buf, msg=name)
    octnet.eval(), dense.eval()
    torch.testing.assert_close(octnet(o), dense(fast.to_dense(o)), rtol=1e-9, atol=1e-10)


def test_orientation_output_is_a_unit_quaternion():
    net = models.OrientationResNet(8).eval()
    occ = torch.from_numpy(np.random.default_rng(0).random((3, 8, 8, 8)) < 0.2)
    q = net(fast.from_occupancy(occ))
    assert q.shape == (3, 4)
    torch.testing.assert_close(q.norm(dim=1), torch.ones(3))


def test_global_pool_of_the_network_is_the_octree_global_pool_not_to_dense():
    net = models.ShapeResNet(16)
    assert isinstance(net.pool, onn.OctGlobalPool) and net.pool.mode == "max"
    assert not any(isinstance(m, onn.OctToDense) for m in net.modules())


def test_networks_reject_wrong_inputs():
    octnet, dense = models.ShapeResNet(16), models.ShapeResNet(16, octree=False)
    o8 = fast.from_occupancy(torch.zeros(1, 8, 8, 8, dtype=torch.bool))
    with pytest.raises(ValueError, match=r"grid \(N, 2, 2, 2\)"):
        octnet(o8)
    with pytest.raises(TypeError, match="GridOctree"):
        octnet(torch.zeros(1, 1, 16, 16, 16))
    with pytest.raises(ValueError, match=r"\(N, 1, 16, 16, 16\)"):
        dense(torch.zeros(1, 1, 8, 8, 8))
    with pytest.raises(TypeError, match="tensor"):
        dense(o8)
    with pytest.raises(ValueError, match="n_outputs"):
        models.ShapeResNet(16, n_outputs=0)
    with pytest.raises(ValueError, match="task"):
        models.build("segmentation", 16)
    with pytest.raises(TypeError, match="ShapeResNet"):
        models.dense_twin(nn.Linear(2, 2))


def test_sync_batchnorm_is_plain_batchnorm_without_a_process_group():
    torch.manual_seed(0)
    net = models.ShapeResNet(8).double()
    ref = models.dense_twin(models.dense_twin(net))          # an unconverted copy
    models.convert_sync_batchnorm(net)
    assert any(isinstance(m, models.OctSyncBatchNorm) for m in net.modules())
    o = _fully_split(2, 8, 3)
    torch.testing.assert_close(net(o), ref(o))
    dense = models.convert_sync_batchnorm(models.dense_twin(ref))
    assert any(isinstance(m, models.DenseSyncBatchNorm3d) for m in dense.modules())
    torch.testing.assert_close(dense(fast.to_dense(o)), ref(o))


# ------------------------------------------------------------- shipped weights
def test_pretrained_rejects_unknown_names_listing_the_known_ones():
    with pytest.raises(ValueError, match="known"):
        models.pretrained("no-such-model")


@pytest.mark.parametrize("name", sorted(models.PRETRAINED))
def test_pretrained_models_load_in_eval_mode_and_classify_in_any_pose_and_scale(name):
    import trimesh

    from thesislib import data
    from thesislib.octree import modelnet

    model = models.pretrained(name)
    assert not model.training
    spec = models.PRETRAINED[name]
    data.verify(spec["file"])
    if model.task != "classification":
        return
    shapes = modelnet.shapes("test")[::50][:4]
    meshes = [modelnet.load_shape(s) for s in shapes]
    labels = models.classify(model, meshes)
    assert all(lab in modelnet.CLASSES for lab in labels)
    moved = []
    for m in meshes:                 # other units and position: normalisation makes them identical
        m2 = m.copy()
        m2.apply_scale(37.5)
        m2.apply_translation([1e3, -20.0, 5.0])
        moved.append(m2)
    assert models.classify(model, moved) == labels
    with pytest.raises(TypeError, match="Trimesh"):
        models.classify(model, [np.zeros((3, 3))])
    assert models.classify(model, trimesh.creation.box((1.0, 2.0, 0.5)))[0] in modelnet.CLASSES


@pytest.mark.parametrize("name", sorted(n for n in models.PRETRAINED if "orientation" in n))
def test_shipped_orientation_nets_on_rotations_and_units_they_never_saw(name):
    """Generality: test chairs under fresh rotations (another seed than the test set's), in other units."""
    from thesislib.octree import modelnet

    model = models.pretrained(name)
    R = model.resolution
    chairs = modelnet.shapes("test", classes=("chair",))[::5]                 # 5 unseen chairs
    qs = modelnet.random_orientations(2 * len(chairs), seed=12345, max_angle=15.0)
    meshes = {s.name: modelnet.load_off(raw, s.member) for s, raw in modelnet.read_member(chairs)}
    octs, moved = [], []
    for k, q in enumerate(qs):
        m = meshes[chairs[k // 2].name]
        octs.append(modelnet.octree(m, R, modelnet.quat_to_matrix(q)))
        m2 = m.copy()
        m2.apply_scale(0.01)                                                   # other units, far away
        m2.apply_translation([250.0, -3.0, 40.0])
        moved.append(modelnet.octree(m2, R, modelnet.quat_to_matrix(q)))
    with torch.no_grad():
        pred = model(modelnet.batch_octrees(octs)).double().numpy()
        pred_moved = model(modelnet.batch_octrees(moved)).double().numpy()
    np.testing.assert_allclose(np.linalg.norm(pred, axis=1), 1.0, atol=1e-5)    # unit quaternions
    err = modelnet.angular_error(pred, qs, degrees=True)
    ident = modelnet.angular_error(np.tile([1.0, 0, 0, 0], (len(qs), 1)), qs, degrees=True)
    assert np.mean(err) < 0.75 * np.mean(ident), (np.mean(err), np.mean(ident))
    # normalisation into the grid: scale and position do not change the input, hence not the estimate
    assert np.mean(modelnet.angular_error(pred_moved, pred, degrees=True)) < 0.5


def test_shipped_classifier_is_right_on_80_percent_of_the_250_test_meshes_as_its_results_file_says():
    """Issue 12's target from the user's side: the raw test meshes through ``classify`` (normalisation,
    voxelization, grid-octree, network) give at least 80 % accuracy, and the same accuracy as the
    evaluation recorded in the results file of the shipped run (cached octrees of the training loop) up to
    one shape."""
    import json

    from thesislib import data
    from thesislib.octree import modelnet

    model = models.pretrained("modelnet10-32")
    test = modelnet.shapes("test")
    assert len(test) == 250
    meshes, truth = [], []
    for s, raw in modelnet.read_member(test):
        meshes.append(modelnet.load_off(raw, s.member))
        truth.append(s.cls)
    pred = models.classify(model, meshes)
    acc = float(np.mean([p == t for p, t in zip(pred, truth)]))
    recorded = json.loads(data.path("results/octnet/epochs-20/classification-octnet-r32-s0.json").read_text())
    assert acc >= 0.80, acc
    assert abs(acc - recorded["accuracy"]) <= 1 / 250 + 1e-12, (acc, recorded["accuracy"])


def test_from_checkpoint_rebuilds_the_same_function_in_either_representation():
    torch.manual_seed(3)
    for octree in (True, False):
        net = models.ShapeResNet(8, octree).eval()
        ck = dict(state_dict=net.state_dict(), task="classification", resolution=8,
                  arch="octnet" if octree else "dense", classes=["a"] * 10)
        back = models.from_checkpoint(ck)
        assert back.octree == octree and not back.training and back.classes == ("a",) * 10
        o = _fully_split(2, 8, 4).with_data(_fully_split(2, 8, 4).data.float())
        x = o if octree else fast.to_dense(o)
        torch.testing.assert_close(back(x), net(x), rtol=0, atol=0)
