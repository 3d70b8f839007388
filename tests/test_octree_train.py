"""Training loop (thesislib.octree.train): resume = uninterrupted, DDP 2 procs = 1 proc, dense twin = OctNet.

Tiny configs (8³ and 16³ grids, a handful of octrees, a few steps, float64) so that the
equalities hold to rounding and the module runs in well under a minute.
"""
from __future__ import annotations

import json
import os

import numpy as np
import pytest
import torch
import torch.multiprocessing as mp

from thesislib.octree import fast, models, train


class ListSet(torch.utils.data.Dataset):
    """(GridOctree, target) pairs built in memory: occupancy octrees or fully split random grids."""

    def __init__(self, n: int, r: int, task: str, seed: int, full: bool = False):
        g = np.random.default_rng(seed)
        self.items = []
        for i in range(n):
            if full:                      # every voxel a leaf: OctNet == dense twin exactly
                o = fast.from_dense(torch.from_numpy(g.standard_normal((1, 1, r, r, r))))
            else:
                occ = g.random((r, r, r)) < 0.05
                occ[: 1 + i % (r // 2)] |= i % 2 == 0
                o = fast.from_occupancy(torch.from_numpy(occ[None]))
            if task == "classification":
                y = int(i % models.N_CLASSES)
            else:
                q = g.standard_normal(4) * [0.05, 0.1, 0.1, 0.1] + [1, 0, 0, 0]
                y = torch.from_numpy(q / np.linalg.norm(q)).float()
            self.items.append((o, y))

    def __len__(self):
        return len(self.items)

    def __getitem__(self, i):
        return self.items[i]


def _cfg(**kw):
    base = dict(task="classification", resolution=8, arch="octnet", epochs=2, seed=3, batch=4,
                dtype="float64", ckpt_every=2)
    base.update(kw)
    return train.TrainConfig(**base)


def _weights(ckpt_dir, cfg):
    return torch.load(os.path.join(ckpt_dir, f"{cfg.name}.weights.pt"), weights_only=True)["state_dict"]


def _assert_same_state(a, b, exact=True):
    assert list(a) == list(b)
    for k in a:
        if exact:
            assert torch.equal(a[k], b[k]), k
        else:
            torch.testing.assert_close(a[k], b[k], rtol=1e-7, atol=1e-9, msg=k)


def test_resume_after_interruption_equals_uninterrupted(tmp_path):
    tr, te = ListSet(12, 8, "classification", 0), ListSet(4, 8, "classification", 1)
    cfg = _cfg()
    full = train.run(cfg, tr, te, tmp_path / "a", tmp_path / "a", progress=False, log=lambda s: None)
    stop = train.run(_cfg(max_steps=4), tr, te, tmp_path / "b", tmp_path / "b", progress=False, log=lambda s: None)
    assert stop["interrupted"] and stop["steps"] == 4 and stop["epochs_done"] == 1   # mid-epoch 2
    lines = []
    done = train.run(cfg, tr, te, tmp_path / "b", tmp_path / "b", progress=False, log=lines.append)
    assert any("resumed at epoch 1 step 1" in s for s in lines)
    _assert_same_state(_weights(tmp_path / "a", cfg), _weights(tmp_path / "b", cfg))
    assert done["accuracy"] == full["accuracy"] and done["confusion"] == full["confusion"]
    assert done["steps"] == full["steps"] == 2 * (12 // 4)
    on_disk = json.loads((tmp_path / "b" / f"{cfg.name}.json").read_text())
    assert on_disk["history"] == done["history"] and len(on_disk["history"]) == 2
    # a checkpoint of another configuration is refused, not silently resumed
    with pytest.raises(ValueError, match="belongs to"):
        bad = _cfg(lr=2e-3)
        (tmp_path / "b" / f"{bad.name}.ckpt.pt").write_bytes((tmp_path / "b" / f"{cfg.name}.ckpt.pt").read_bytes())
        train.run(bad, tr, te, None, tmp_path / "b", progress=False, log=lambda s: None)


def _ddp_worker(rank, world, init, tr, te, cfg, out):
    import torch.distributed as dist

    torch.set_num_threads(1)
    dist.init_process_group("gloo", init_method=init, rank=rank, world_size=world)
    try:
        train.run(cfg, tr, te, None, out, progress=False, log=lambda s: None)
    finally:
        dist.destroy_process_group()


@pytest.mark.parametrize("task", ["classification", "orientation"])
def test_ddp_two_processes_equal_one_process_on_the_same_global_batch(tmp_path, task):
    tr, te = ListSet(4, 8, task, 5), ListSet(4, 8, task, 6)
    cfg = _cfg(task=task, epochs=1, batch=4)         # one global batch: one synchronised step
    train.run(cfg, tr, te, None, tmp_path / "one", progress=False, log=lambda s: None)
    mp.spawn(_ddp_worker, args=(2, f"file://{tmp_path / 'rdv'}", tr, te, cfg, str(tmp_path / "two")),
             nprocs=2, join=True)
    # same steps up to rounding (the synchronised BN sums moments across the two halves)
    _assert_same_state(_weights(tmp_path / "one", cfg), _weights(tmp_path / "two", cfg), exact=False)


@pytest.mark.parametrize("task", ["classification", "orientation"])
def test_dense_twin_trains_exactly_like_the_octnet_on_fully_split_input(tmp_path, task):
    tr, te = ListSet(8, 16, task, 7, full=True), ListSet(2, 16, task, 8, full=True)
    res = {}
    for arch in ("octnet", "dense"):
        cfg = _cfg(task=task, resolution=16, arch=arch, epochs=1, batch=4)
        res[arch] = train.run(cfg, tr, te, None, tmp_path, progress=False, log=lambda s: None)
        res[arch + "_w"] = _weights(tmp_path, cfg)
    _assert_same_state(res["octnet_w"], res["dense_w"], exact=False)
    assert res["octnet"]["parameters"] == res["dense"]["parameters"]


def test_metrics_confusion_matrix_and_angular_error():
    logits = np.eye(10)[[0, 1, 1, 3]] + 0.0
    m = train.metrics("classification", logits, np.array([0, 1, 2, 3]))
    assert m["accuracy"] == 0.75
    conf = np.array(m["confusion"])
    assert conf.sum() == 4 and conf[2, 1] == 1 and np.trace(conf) == 3
    assert m["per_class_accuracy"][2] == 0.0 and m["per_class_accuracy"][4] is None
    half = np.deg2rad(10.0) / 2
    q = np.array([[np.cos(half), np.sin(half), 0, 0]])
    o = train.metrics("orientation", q, np.array([[1.0, 0, 0, 0]]))
    assert abs(o["mean_angle_deg"] - 10.0) < 1e-9


def test_batch_order_is_a_seeded_permutation_per_epoch():
    a = train.batch_order(10, 3, 0, 0)
    assert len(a) == 3 and all(len(b) == 3 for b in a) and len(set(sum(a, []))) == 9
    assert a == train.batch_order(10, 3, 0, 0) and a != train.batch_order(10, 3, 0, 1)


def test_config_and_run_reject_bad_input(tmp_path):
    with pytest.raises(ValueError, match="arch"):
        _cfg(arch="pointnet")
    with pytest.raises(ValueError, match="resolution"):
        _cfg(resolution=12)
    with pytest.raises(ValueError, match="epochs"):
        _cfg(epochs=0)
    with pytest.raises(ValueError, match="train_set"):
        train.run(_cfg(batch=8), ListSet(4, 8, "classification", 0), ListSet(2, 8, "classification", 0),
                  None, tmp_path, progress=False)


def test_step_decay_schedule_and_resume_across_the_drop(tmp_path):
    cfg = _cfg(epochs=3, lr_drop=(1, 2), lr_gamma=0.5)
    assert [cfg.lr_at(e) for e in range(4)] == [1e-3, 5e-4, 2.5e-4, 2.5e-4]
    assert _cfg().resume_key() == {k: v for k, v in cfg.resume_key().items() if k not in ("lr_drop", "lr_gamma")}
    tr, te = ListSet(8, 8, "classification", 2), ListSet(4, 8, "classification", 3)
    full = train.run(cfg, tr, te, None, tmp_path / "a", progress=False, log=lambda s: None)
    assert [h["lr"] for h in full["history"]] == [1e-3, 5e-4, 2.5e-4]
    # stopped mid-epoch 2 (after the first drop), resumed: the same weights as the uninterrupted run
    stop = train.run(_cfg(epochs=3, lr_drop=(1, 2), lr_gamma=0.5, max_steps=3), tr, te, None, tmp_path / "b",
                     progress=False, log=lambda s: None)
    assert stop["interrupted"]
    train.run(cfg, tr, te, None, tmp_path / "b", progress=False, log=lambda s: None)
    _assert_same_state(_weights(tmp_path / "a", cfg), _weights(tmp_path / "b", cfg))
    # the schedule changes the trajectory: a constant-rate run ends elsewhere
    const = _cfg(epochs=3)
    train.run(const, tr, te, None, tmp_path / "c", progress=False, log=lambda s: None)
    w_a, w_c = _weights(tmp_path / "a", cfg), _weights(tmp_path / "c", const)
    assert any(not torch.equal(w_a[k], w_c[k]) for k in w_a if w_a[k].is_floating_point())
    for bad, word in (((0,), "lr_drop"), ((3, 2), "lr_drop"), ("5", "lr_drop")):
        with pytest.raises((ValueError, TypeError), match=word):
            _cfg(lr_drop=bad)
    with pytest.raises(ValueError, match="lr_gamma"):
        _cfg(lr_drop=(1,), lr_gamma=0.0)


def test_epoch_steps_equals_a_plain_adam_loop_and_keeps_the_books(tmp_path):
    """The shared step bookkeeping (also used by train_segmentation): same weights as a hand-written loop."""
    g = torch.Generator().manual_seed(0)
    xs, ys = torch.randn(6, 4, 3, generator=g, dtype=torch.float64), torch.randn(6, 4, 1, generator=g, dtype=torch.float64)

    def make():
        torch.manual_seed(1)
        m = torch.nn.Linear(3, 1).double()
        return m, torch.optim.Adam(m.parameters(), lr=1e-2)

    ref, ref_opt = make()
    losses = []
    for t in range(6):
        loss = ((ref(xs[t]) - ys[t]) ** 2).mean()
        ref_opt.zero_grad()
        loss.backward()
        ref_opt.step()
        losses.append(float(loss.detach()))
    m, opt = make()
    state, saves, seen = train.new_state(), [], []

    def step(t):
        return ((m(xs[t]) - ys[t]) ** 2).mean()

    step.around = lambda t: (seen.append(t), __import__("contextlib").nullcontext())[1]
    assert not train.epoch_steps(state, 6, step, opt, max_steps=None, ckpt_every=4,
                                 save=lambda: saves.append(state["step"]))
    _assert_same_state(ref.state_dict(), m.state_dict())
    assert state["epoch_losses"] == losses and len(state["step_times"]) == 6 and seen == list(range(6))
    assert saves == [4] and state["step"] == state["global_step"] == 6   # no save at the epoch's end
    train.end_epoch(state, {"x": 1})
    assert (state["epoch"], state["step"], state["epoch_losses"], state["final_eval"]) == (1, 0, [], {"x": 1})
    # an interruption stops after the step that reaches max_steps
    st = train.new_state()
    m2, opt2 = make()
    assert train.epoch_steps(st, 6, lambda t: ((m2(xs[t]) - ys[t]) ** 2).mean(), opt2, max_steps=2,
                             ckpt_every=100, save=lambda: None)
    assert st["step"] == st["global_step"] == 2
    # checkpoints round-trip model, optimiser and books; another key is refused
    f = tmp_path / "c.ckpt.pt"
    assert train.load_checkpoint(f, {"k": 1}, m, opt) is None
    train.save_checkpoint(f, {"k": 1}, m, opt, state)
    m3, opt3 = make()
    back = train.load_checkpoint(f, {"k": 1}, m3, opt3)
    assert back["epoch_losses"] == [] and back["epoch"] == 1
    _assert_same_state(m.state_dict(), m3.state_dict())
    assert opt3.state_dict()["state"][0]["step"] == 6
    with pytest.raises(ValueError, match="belongs to"):
        train.load_checkpoint(f, {"k": 2}, m3, opt3)
