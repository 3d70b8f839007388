"""Training CLI (thesis §3.4.1–3.4.2): losses, patches, resume, DDP equivalence."""
from __future__ import annotations

import json
import os
import socket
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.multiprocessing as mp

from thesislib.depth.patches import DepthScaling, load_maps, make_patches
from thesislib.depth.train import (_build, load_config, loss_fn, lr_factor, main, resolve_files,
                                   train)

torch.set_num_threads(1)


def _write_maps(root: Path, split: str, n: int, seed: int, shape=(72, 80)) -> None:
    rng = np.random.default_rng(seed)
    (root / split).mkdir(parents=True, exist_ok=True)
    H, W = shape
    yy, xx = np.mgrid[:H, :W]
    for i in range(n):
        d = 90.0 + 0.2 * xx + 0.1 * yy
        for _ in range(4):
            cy, cx, r = rng.integers(0, H), rng.integers(0, W), rng.integers(6, 20)
            d[(yy - cy) ** 2 + (xx - cx) ** 2 < r * r] = rng.uniform(90, 200)
        np.savez(root / split / f"{i:05d}.npz", disparity=d.astype(np.float32),
                 valid=np.ones((H, W), bool))


@pytest.fixture(scope="module")
def renders(tmp_path_factory):
    root = tmp_path_factory.mktemp("renders")
    _write_maps(root, "train", 4, 0)
    _write_maps(root, "val", 1, 1)
    return root


def _cfg(renders, out, **kw):
    cfg = {"model": {"name": "MSRCNN", "n": 1, "up": "d", "residual": True, "width": 4},
           "factor": 4, "train": {"dir": str(renders), "split": "train"},
           "val": {"dir": str(renders), "split": "val"}, "epochs": 3, "batch_size": 4,
           "patch_size": 32, "val_size": 64, "out_dir": str(out), "seed": 3}
    cfg.update(kw)
    return cfg


# ---------------------------------------------------------------------------- losses
def test_losses_match_equations():
    rng = np.random.default_rng(0)
    f = torch.from_numpy(rng.normal(size=(2, 1, 5, 5)))
    t = torch.from_numpy(rng.normal(size=(2, 1, 5, 5)) * 0.01)
    r = (f - t).abs().numpy()
    assert float(loss_fn("mse", f, t)) == pytest.approx(float((r ** 2).mean()))
    assert float(loss_fn("mae", f, t)) == pytest.approx(float(r.mean()))
    for eps in (0.004, 0.008, 0.016, 0.5):
        h = np.where(r <= eps, r ** 2 / (2 * eps), r - eps / 2)
        assert float(loss_fn("huber", f, t, eps=eps)) == pytest.approx(float(h.mean()))


def test_loss_masks_invalid_pixels_per_patch():
    f = torch.zeros(2, 1, 2, 2, dtype=torch.float64)
    t = torch.tensor([[[[1.0, 3.0], [100.0, 100.0]]], [[[2.0, 2.0], [2.0, 2.0]]]],
                     dtype=torch.float64)
    v = torch.tensor([[[[True, True], [False, False]]], [[[True] * 2] * 2]])
    # patch means 2 and 2 -> 2
    assert float(loss_fn("mae", f, t, v)) == pytest.approx(2.0)


def test_huber_is_c1_at_eps():
    eps = 0.01
    x = torch.tensor([eps - 1e-7, eps + 1e-7], dtype=torch.float64, requires_grad=True)
    v = torch.stack([loss_fn("huber", x[i:i + 1].view(1, 1, 1, 1), torch.zeros(1, 1, 1, 1,
                     dtype=torch.float64), eps=eps) for i in range(2)])
    g = torch.autograd.grad(v.sum(), x)[0]
    assert abs(float(v[1].detach() - v[0].detach())) < 1e-6 and abs(float(g[1] - g[0])) < 1e-4


# --------------------------------------------------------------------------- patches
def test_patches_are_degraded_targets_and_reproducible(renders):
    from thesislib.depth.degradation import degrade
    maps = load_maps(resolve_files({"dir": str(renders), "split": "train"}))
    clean = [{"method": "bicubic", "noise": None}]
    a = make_patches(maps, [5, 0, 7], epoch=2, seed=1, factor=4, size=32, degradations=clean,
                     quantize=False)
    b = make_patches(maps, [7], epoch=2, seed=1, factor=4, size=32, degradations=clean,
                     quantize=False)
    np.testing.assert_array_equal(a[0][2], b[0][0])   # independent of order/batch
    np.testing.assert_array_equal(a[1][2], b[1][0])
    for lr, hr in zip(a[0], a[1]):
        np.testing.assert_allclose(lr[0], degrade(hr[0].astype(np.float64), 4, None),
                                   atol=1e-4)
    # each target is a crop of its map, up to one of the 8 symmetries of the square
    d = maps[0][0]
    hr = a[1][1, 0]
    found = False
    for k in range(4):
        for flip in (False, True):
            p = np.rot90(hr, k)
            p = p[:, ::-1] if flip else p
            for r in range(d.shape[0] - 31):
                for c in range(d.shape[1] - 31):
                    if np.array_equal(d[r:r + 32, c:c + 32], p):
                        found = True
    assert found
    noisy = make_patches(maps, [0, 1, 2, 3], epoch=0, seed=1, factor=4, size=32)
    assert np.all(noisy[0] == np.round(noisy[0]))       # quantized like the 8-bit files
    res = noisy[0] - np.stack([degrade(h[0].astype(np.float64), 4, None)
                               for h in noisy[1]])[:, None]
    assert 1.0 < res.std() < 15.0                         # sigma = 651/d, d ~ 90..200


def test_patch_errors(renders):
    maps = load_maps(resolve_files({"dir": str(renders), "split": "train"}))
    with pytest.raises(ValueError, match="multiple of factor"):
        make_patches(maps, [0], epoch=0, seed=0, factor=4, size=30)
    with pytest.raises(ValueError, match="smaller than size"):
        make_patches(maps, [0], epoch=0, seed=0, factor=4, size=128)
    with pytest.raises(ValueError, match=r"indices must be in \[0, 16\)"):
        make_patches(maps, [16], epoch=0, seed=0, factor=4, size=32)
    with pytest.raises(ValueError, match="degradations"):
        make_patches(maps, [0], epoch=0, seed=0, factor=4, size=32,
                     degradations=[{"method": "lanczos", "noise": None}])


def test_degradation_mix_draws_each_kind(renders):
    from thesislib.depth.degradation import degrade
    maps = load_maps(resolve_files({"dir": str(renders), "split": "train"}))
    mix = [{"method": "bicubic", "noise": None, "weight": 1},
           {"method": "nearest", "noise": None, "weight": 1}]
    lr, hr, _ = make_patches(maps, range(16), epoch=0, seed=0, factor=4, size=32,
                             degradations=mix, quantize=False)
    kinds = []
    for s, t in zip(lr, hr):
        t = t[0].astype(np.float64)
        kinds.append([m for m in ("bicubic", "nearest")
                      if np.allclose(s[0], degrade(t, 4, None, method=m), atol=1e-4)])
    assert all(len(k) >= 1 for k in kinds)
    assert {"bicubic", "nearest"} <= {k[0] for k in kinds}


def test_load_maps_rejects_bad_files(tmp_path):
    np.savez(tmp_path / "a.npz", depth=np.ones((4, 4)))
    with pytest.raises(ValueError, match="no 'disparity'"):
        load_maps([tmp_path / "a.npz"])
    np.savez(tmp_path / "b.npz", disparity=-np.ones((4, 4)))
    with pytest.raises(ValueError, match="> 0"):
        load_maps([tmp_path / "b.npz"])


def test_scaling_roundtrip_and_errors():
    s = DepthScaling(10.0, 200.0, (70, 220))
    d = np.array([10.0, 210.0])
    np.testing.assert_allclose(s.to_net(d), [0.0, 1.0])
    np.testing.assert_allclose(s.from_net(s.to_net(d)), d)
    assert DepthScaling.from_dict(s.to_dict()) == s
    with pytest.raises(ValueError, match="scale"):
        DepthScaling(0.0, 0.0)
    with pytest.raises(ValueError, match="train_range"):
        DepthScaling(0.0, 1.0, (5, 5))


# ---------------------------------------------------------------------------- config
def test_config_errors(renders, tmp_path):
    good = _cfg(renders, tmp_path / "o")
    for bad, msg in [({"lr": 0}, "lr"), ({"loss": {"name": "l3"}}, "loss"),
                     ({"val_metric": "psnr"}, "val_metric"), ({"batch": 3}, "unknown key"),
                     ({"out_dir": None}, "out_dir")]:
        with pytest.raises(ValueError, match=msg):
            load_config({**good, **bad})
    p = tmp_path / "c.txt"
    p.write_text("{}")
    with pytest.raises(ValueError, match=".yaml, .yml or .json"):
        load_config(p)
    with pytest.raises(ValueError, match="need count=9"):
        resolve_files({"dir": str(renders), "split": "train", "count": 9})


# ------------------------------------------------------------------- train & resume
def test_training_lowers_the_validation_error(renders, tmp_path):
    res = train(_cfg(renders, tmp_path / "o", epochs=4, model={"name": "MSRCNN", "n": 1,
                     "up": "d", "residual": True, "width": 8}, lr=3e-3), progress=False)
    h = res["history"]
    assert len(h) == 4 and res["best_epoch"] >= 1
    assert min(r["val_MAE"] for r in h) == pytest.approx(res["best"]["MAE"])
    assert (tmp_path / "o" / "best.pt").is_file()
    hist = json.loads((tmp_path / "o" / "history.json").read_text())
    assert hist["best"]["epoch"] == res["best_epoch"]
    # the selected model is the one with the lowest validation MAE, and it is saved
    best = torch.load(tmp_path / "o" / "best.pt", weights_only=False)
    assert best["epoch"] == res["best_epoch"] and best["val"]["MAE"] == res["best"]["MAE"]


def _weights(path):
    return torch.load(path, weights_only=False)["model"]


def test_resume_equals_uninterrupted(renders, tmp_path):
    full = train(_cfg(renders, tmp_path / "full"), progress=False)
    part = train(_cfg(renders, tmp_path / "part"), progress=False, stop_after_epoch=1)
    assert len(part["history"]) == 1
    # the killed run left an atomic checkpoint and no temporary files
    assert not list((tmp_path / "part").glob("*.tmp*"))
    resumed = train(_cfg(renders, tmp_path / "part"), progress=False)
    a, b = _weights(tmp_path / "full" / "last.pt"), _weights(tmp_path / "part" / "last.pt")
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=0)
    assert [r["train_loss"] for r in full["history"]] == \
        [r["train_loss"] for r in resumed["history"]]
    with pytest.raises(ValueError, match="another config"):
        train(_cfg(renders, tmp_path / "part", lr=5e-4), progress=False)


def test_cosine_schedule_values_and_errors():
    sch = {"name": "cosine", "epochs": 4, "min_factor": 0.1}
    # eta_e / eta_0 = m + (1 - m) (1 + cos(pi e / E)) / 2, constant m after E epochs
    want = [1.0, 0.1 + 0.9 * (1 + np.cos(np.pi / 4)) / 2, 0.55,
            0.1 + 0.9 * (1 + np.cos(3 * np.pi / 4)) / 2, 0.1, 0.1]
    np.testing.assert_allclose([lr_factor(sch, e) for e in range(6)], want, rtol=0, atol=1e-15)
    assert lr_factor(None, 7) == 1.0
    for bad, msg in (({"name": "step", "epochs": 3}, "cosine"),
                     ({"name": "cosine", "epochs": 0}, "epochs"),
                     ({"name": "cosine", "epochs": 3, "min_factor": 1.5}, "min_factor"),
                     ({"name": "cosine", "epochs": 3, "gamma": 0.5}, "unknown")):
        with pytest.raises(ValueError, match=msg):
            lr_factor(bad, 0)


def test_cosine_schedule_reaches_adam_and_resumes_exactly(renders, tmp_path):
    sch = {"name": "cosine", "epochs": 3, "min_factor": 0.2}
    full = train(_cfg(renders, tmp_path / "full", lr=2e-3, lr_schedule=sch), progress=False)
    assert [r["lr_factor"] for r in full["history"]] == [lr_factor(sch, e) for e in range(3)]
    # the optimizer of the last epoch ran at the scheduled rate
    state = torch.load(tmp_path / "full" / "last.pt", weights_only=False)
    assert state["optimizer"]["param_groups"][0]["lr"] == pytest.approx(2e-3 * lr_factor(sch, 2))
    train(_cfg(renders, tmp_path / "part", lr=2e-3, lr_schedule=sch), progress=False,
          stop_after_epoch=2)
    train(_cfg(renders, tmp_path / "part", lr=2e-3, lr_schedule=sch), progress=False)
    a, b = _weights(tmp_path / "full" / "last.pt"), _weights(tmp_path / "part" / "last.pt")
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=0)
    # a schedule changes the run: a constant-rate run from the same seed ends elsewhere
    train(_cfg(renders, tmp_path / "const", lr=2e-3), progress=False)
    c = _weights(tmp_path / "const" / "last.pt")
    assert any((a[k] - c[k]).abs().max() > 0 for k in a)
    with pytest.raises(ValueError, match="another config"):
        train(_cfg(renders, tmp_path / "part", lr=2e-3,
                   lr_schedule={"name": "cosine", "epochs": 5}), progress=False)
    with pytest.raises(ValueError, match="min_factor"):
        load_config(_cfg(renders, tmp_path / "x", lr_schedule={"name": "cosine", "epochs": 2,
                                                                "min_factor": -1}))


def test_init_starts_from_the_given_weights(renders, tmp_path):
    train(_cfg(renders, tmp_path / "a", epochs=2), progress=False)
    start = _weights(tmp_path / "a" / "best.pt")
    # one Adam step moves each weight by about lr: with lr 1e-30 the run keeps the init
    train(_cfg(renders, tmp_path / "b", epochs=1, lr=1e-30, init=str(tmp_path / "a" / "best.pt")),
          progress=False)
    got = _weights(tmp_path / "b" / "last.pt")
    for k in start:
        torch.testing.assert_close(got[k], start[k], rtol=0, atol=1e-20)
    # without init the same config starts elsewhere (orthogonal initialization)
    train(_cfg(renders, tmp_path / "c", epochs=1, lr=1e-30), progress=False)
    assert any((_weights(tmp_path / "c" / "last.pt")[k] - start[k]).abs().max() > 1e-3
               for k in start)
    with pytest.raises(ValueError, match="holds network"):
        train(_cfg(renders, tmp_path / "d", epochs=1, init=str(tmp_path / "a" / "best.pt"),
                   model={"name": "MSRCNN", "n": 2, "up": "d", "residual": True, "width": 4}),
              progress=False)
    with pytest.raises(ValueError, match="does not exist"):
        train(_cfg(renders, tmp_path / "e", epochs=1, init=str(tmp_path / "nope.pt")),
              progress=False)


def test_init_of_a_smaller_factor_grows_the_network(renders, tmp_path):
    """A x4 checkpoint starts a x8 run: its stages, then its last stage again (grow_factor)."""
    train(_cfg(renders, tmp_path / "a", epochs=1), progress=False)
    x4 = _weights(tmp_path / "a" / "best.pt")
    train(_cfg(renders, tmp_path / "b", epochs=1, lr=1e-30, factor=8,
               init=str(tmp_path / "a" / "best.pt")), progress=False)
    got = _weights(tmp_path / "b" / "last.pt")
    for k, v in got.items():
        src = k.replace("stages.2.", "stages.1.")
        torch.testing.assert_close(v, x4[src], rtol=0, atol=1e-20)
    with pytest.raises(ValueError, match="smaller one"):  # x8 weights cannot start a x4 run
        train(_cfg(renders, tmp_path / "c", epochs=1, init=str(tmp_path / "b" / "last.pt")),
              progress=False)


def test_cli_yaml(renders, tmp_path):
    import yaml
    cfg = _cfg(renders, tmp_path / "cli", epochs=1, max_steps_per_epoch=1)
    p = tmp_path / "c.yaml"
    p.write_text(yaml.safe_dump(cfg))
    assert main(["--config", str(p), "--no-progress"]) == 0
    assert (tmp_path / "cli" / "best.pt").is_file()


# -------------------------------------------------------------------------------- DDP
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _ddp_worker(rank, world, port, cfg):
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), WORLD_SIZE=str(world),
                      RANK=str(rank), LOCAL_RANK=str(rank))
    torch.set_num_threads(1)
    train(cfg, resume=False, progress=False)
    import torch.distributed as dist
    dist.destroy_process_group()


def test_ddp_two_processes_equal_one_process(renders, tmp_path):
    kw = dict(epochs=1, max_steps_per_epoch=2, batch_size=4)
    one = _cfg(renders, tmp_path / "one", **kw)
    two = _cfg(renders, tmp_path / "two", **kw)
    train(one, resume=False, progress=False)
    mp.start_processes(_ddp_worker, args=(2, _free_port(), two), nprocs=2, join=True,
                       start_method="spawn")
    a, b = _weights(tmp_path / "one" / "last.pt"), _weights(tmp_path / "two" / "last.pt")
    assert torch.load(tmp_path / "one" / "last.pt", weights_only=False)["history"][0][
        "steps"] == 2
    torch.manual_seed(3)
    init = _build(load_config(one)).state_dict()
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=1e-6)
    # ... and the two steps did move the weights (Adam: about lr per step)
    assert max(float((a[k] - init[k]).abs().max()) for k in a) > 1e-4
