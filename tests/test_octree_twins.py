"""Trained weights in the other representation (thesislib.octree.twins, §4.4.1)."""
from __future__ import annotations

import pytest
import torch

from thesislib.octree import fast, models, twins


def _items(n: int, r: int, seed: int, split: bool):
    g = torch.Generator().manual_seed(seed)
    if split:                                    # every voxel a leaf: octree == dense tensor
        x = torch.randn(n, 1, r, r, r, generator=g)
    else:                                        # blocky occupancy: large cells, pooled features differ
        x = (torch.rand(n, 1, r // 4, r // 4, r // 4, generator=g) > 0.6).float()
        x = x.repeat_interleave(4, 2).repeat_interleave(4, 3).repeat_interleave(4, 4)
    labels = torch.randint(0, 10, (n,), generator=g)
    return [(fast.from_dense(x[i:i + 1]), int(labels[i])) for i in range(n)]


def _weights_file(tmp_path, arch: str, seed: int, r: int = 8):
    torch.manual_seed(seed)
    m = models.build("classification", r, octree=arch == "octnet")
    f = tmp_path / f"classification-{arch}-r{r}-s{seed}.weights.pt"
    torch.save(dict(state_dict=m.state_dict(), task="classification", resolution=r, arch=arch), f)
    return m, f


def test_cross_accuracy_is_one_number_on_fully_split_inputs(tmp_path):
    _, f = _weights_file(tmp_path, "octnet", 0)
    model = twins.load_weights(f)
    assert model.octree and not model.training
    test = _items(12, 8, 1, split=True)
    acc = twins.cross_accuracy(model, test)
    assert acc["octnet"] == acc["dense"]         # same function where no cell is larger than a voxel


def test_the_two_representations_differ_on_large_cells_and_the_table_collects_them(tmp_path):
    m, _ = _weights_file(tmp_path, "octnet", 0)
    _weights_file(tmp_path, "dense", 0)
    test = _items(6, 8, 2, split=False)
    o = fast.from_dense(torch.cat([fast.to_dense(t[0]) for t in test]))
    assert o.n_leaves < len(test) * 8 ** 3
    with torch.no_grad():
        a, b = m.eval()(o), models.dense_twin(m)(fast.to_dense(o))
    assert (a - b).abs().max() > 1e-4           # cell-averaged features are a different function
    table = twins.twin_table(8, [0], tmp_path, test_set=test)
    assert set(table["runs"]) == {"classification-octnet-r8-s0", "classification-dense-r8-s0"}
    for t in twins.ARCHS:
        for e in twins.ARCHS:
            assert 0.0 <= table["mean"][t][e] <= 1.0
    assert table["n_test"] == 6


def test_load_weights_names_the_missing_file_and_the_missing_keys(tmp_path):
    with pytest.raises(FileNotFoundError, match="no weights file"):
        twins.load_weights(tmp_path / "nope.weights.pt")
    torch.save({"state_dict": {}}, tmp_path / "bad.pt")
    with pytest.raises(ValueError, match="missing"):
        twins.load_weights(tmp_path / "bad.pt")
    with pytest.raises(ValueError, match="classifier"):
        twins.cross_accuracy(models.OrientationResNet(8), [])
