"""Tests of thesislib.depth.pdnet: PD-Net and the training strategies of Table 3.5 (§3.4.4)."""
import pytest
import torch

from thesislib.depth.networks import MSRCNN
import math

import numpy as np

from thesislib.depth import inference, pdnet
from thesislib.depth.pdnet import STRATEGIES, PDNet, set_training_strategy
from thesislib.variational.unrolled import UnrolledPrimalDual


def _small(**kw):
    torch.manual_seed(0)
    return PDNet(MSRCNN(1, "d", residual=True, factor=2, width=4), n_iter=3, **kw)


def test_untrained_weights_are_one_and_estimate_is_the_net():
    """Zero weight head: W = exp(0) = 1, so an untrained PD-Net is the Net + PD with W = 1."""
    model = _small()
    x = torch.rand(2, 1, 6, 7)
    fd, w = model.estimate(x)
    torch.testing.assert_close(fd, model.net(x), rtol=0, atol=0)
    assert w.shape == (2, 24, 12, 14)
    torch.testing.assert_close(w, torch.ones_like(w))
    assert model(x).shape == (2, 1, 12, 14)
    layer = UnrolledPrimalDual("nlhuber", 3, lam=5e-5, eps=0.01, sigma=1 / 16, n=7)
    torch.testing.assert_close(model(x), layer(model.net(x)), rtol=0, atol=0)


def test_weights_lie_in_unit_interval_and_follow_the_head():
    model = _small()
    with torch.no_grad():
        model.weight_head.weight.normal_(0, 1.0)
    _, w = model.estimate(torch.rand(1, 1, 6, 7))
    w = w.detach()
    assert float(w.min()) > 0 and float(w.max()) <= 1
    assert float(w.std()) > 1e-3


def test_large_lambda_reduces_pdnet_to_the_network():
    model = _small(lam=1e9)
    x = torch.rand(2, 1, 6, 7, dtype=torch.float64)
    model = model.double()
    with torch.no_grad():
        assert (model(x) - model.net(x)).abs().max() < 1e-6


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_each_strategy_changes_only_its_parameters(strategy):
    model = _small()
    with torch.no_grad():  # make the weight head non-trivial so every parameter gets a gradient
        model.weight_head.weight.normal_(0, 0.1)
    before = {k: v.detach().clone() for k, v in model.named_parameters()}
    params = set_training_strategy(model, strategy)
    opt = torch.optim.SGD(params, lr=1e-2)
    x, t = torch.rand(2, 1, 6, 7), torch.rand(2, 1, 12, 14)
    for _ in range(2):
        opt.zero_grad()
        ((model(x) - t) ** 2).mean().backward()
        opt.step()
    changed = {k for k, v in model.named_parameters() if not torch.equal(v, before[k])}
    var = {k for k in before if k.startswith("variational.")}
    net = set(before) - var
    want = {"net": net, "var": var, "both": net | var}[strategy]
    # every named parameter changed, nothing else (biases of the last layer may stay put only
    # if their gradient is exactly zero, which it is not here)
    assert changed == want


def test_bad_input():
    with pytest.raises(ValueError, match="strategy"):
        set_training_strategy(_small(), "all")
    with pytest.raises(TypeError, match="PDNet"):
        set_training_strategy(MSRCNN(), "net")
    with pytest.raises(ValueError, match="sigma\\*tau"):
        PDNet(MSRCNN(1, "d", factor=2, width=4), sigma=1 / 16, tau=1 / 2)
    with pytest.raises(ValueError, match="n_iter"):
        PDNet(MSRCNN(1, "d", factor=2, width=4), n_iter=0)



# ---------------------------------------------------------------- Table 3.3 settings

@pytest.mark.parametrize("model,n", [("tv", None), ("huber", None), ("tgv", None),
                                     ("nltv", 3), ("nlhuber", 7)])
def test_postprocess_layer_steps(model, n):
    """Every grid setting gives sigma*tau*L^2 = 0.99 and sigma/tau = ratio."""
    grid = pdnet.postprocess_grid(model)
    assert len(grid) >= 4 and all(g["lam"] > 0 for g in grid)
    assert all(("eps" in g) == ("huber" in model) for g in grid)
    for g in grid[:3]:
        layer = pdnet.postprocess_layer(model, n, g, n_iter=4)
        p = layer.params()
        assert layer.step_condition() == pytest.approx(0.99, rel=1e-9)
        assert float((p.sigma / p.tau).detach()) == pytest.approx(g["ratio"], rel=1e-9)
        assert float(p.lam.detach()) == pytest.approx(g["lam"], rel=1e-12)
    with pytest.raises(ValueError, match="model"):
        pdnet.postprocess_grid("tvl1")


# ---------------------------------------------------------------- training (Table 3.5)

def _tiny_run(tmp_path, strategy="both", epochs=2, out="run"):
    """A tiny PD-Net run from a tiny random 'Net' checkpoint on synthetic maps."""
    from thesislib.depth.networks import MSRCNN
    rng = np.random.default_rng(0)
    files = []
    for i in range(3):
        yy, xx = np.mgrid[:80, :80]
        d = 100.0 + 40.0 * (xx > 30 + 10 * i) + 0.2 * yy + rng.normal(0, 0.1, (80, 80))
        f = tmp_path / f"m{i}.npz"
        np.savez(f, depth=d, disparity=d, valid=np.ones_like(d, bool))
        files.append(str(f))
    ck = tmp_path / "net.pt"
    if not ck.is_file():
        torch.manual_seed(0)
        net = MSRCNN(1, "d", residual=True, factor=2, width=4)
        torch.save({"model": net.state_dict(), "spec": {"name": "MSRCNN", "n": 1, "up": "d",
                    "residual": True, "width": 4, "factor": 2},
                    "scaling": {"offset": 145.0, "scale": 25.0, "train_range": [70.0, 220.0]}},
                   ck)
    base = {"model": {"name": "MSRCNN", "n": 1, "up": "d", "residual": True, "width": 4},
            "factor": 2, "train": files[:2], "val": files[2:], "loss": {"name": "huber",
                                                                        "eps": 0.04},
            "degradations": [{"method": "bicubic", "noise": None, "weight": 1.0}],
            "val_degradation": {"method": "bicubic", "noise": None},
            "scaling": {"offset": 145.0, "scale": 25.0, "train_range": [70.0, 220.0]},
            "out_dir": str(tmp_path / "unused")}
    cfg = {"base": base, "init": str(ck), "strategy": strategy, "n_iter": 2, "batch_size": 2,
           "epochs": epochs, "patches_per_map": 2, "patch_size": 32, "val_size": 64,
           "out_dir": str(tmp_path / out),
           "variational": {"lam": 50.0, "eps": 0.01, "ratio": 10.0}}
    return cfg


def test_training_resumes_to_the_same_weights(tmp_path):
    cfg = _tiny_run(tmp_path, out="a")
    full = pdnet.train_pdnet(cfg, progress=False)
    cfg_b = _tiny_run(tmp_path, out="b")
    pdnet.train_pdnet(cfg_b, progress=False, stop_after_epoch=1)
    again = pdnet.train_pdnet(cfg_b, progress=False)
    assert [r["epoch"] for r in again["history"]] == [0, 1, 2]
    a = torch.load(tmp_path / "a" / "last.pt", weights_only=False)["model"]
    b = torch.load(tmp_path / "b" / "last.pt", weights_only=False)["model"]
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    # epoch 0 is the untrained PD-Net; the best checkpoint is the lowest validation MAE
    h = full["history"]
    assert h[0]["steps"] == 0 and full["best"]["MAE"] == min(r["val_MAE"] for r in h)
    with pytest.raises(ValueError, match="another config"):
        pdnet.train_pdnet({**cfg, "lr_net": 5e-4}, progress=False)


def test_schedule_and_stop_after_epoch_resume_exactly(tmp_path):
    """A cosine-scheduled run split over several calls ends with the uninterrupted weights."""
    from thesislib.depth.train import lr_factor
    sch = {"name": "cosine", "epochs": 2, "min_factor": 0.1}
    full = pdnet.train_pdnet({**_tiny_run(tmp_path, out="a"), "lr_schedule": sch},
                             progress=False)
    assert [r["lr_factor"] for r in full["history"][1:]] == [1.0, lr_factor(sch, 1)]
    cfg_b = {**_tiny_run(tmp_path, out="b"), "lr_schedule": sch}
    for stop in (1, 1, 2):  # a repeated stop at an epoch already run does nothing
        got = pdnet.train_pdnet(cfg_b, progress=False, stop_after_epoch=stop)
        assert [r["epoch"] for r in got["history"]] == list(range(stop + 1))
    a = torch.load(tmp_path / "a" / "last.pt", weights_only=False)
    b = torch.load(tmp_path / "b" / "last.pt", weights_only=False)
    assert all(torch.equal(a["model"][k], b["model"][k]) for k in a["model"])
    lrs = [g["lr"] for g in b["optimizer"]["param_groups"]]
    base = [g["lr"] for g in a["optimizer"]["param_groups"]]
    assert lrs == base and lrs[0] == pytest.approx(pdnet.TRAIN_DEFAULTS["lr_net"] * 0.55)
    with pytest.raises(ValueError, match="lr_schedule"):
        pdnet.load_train_config({**_tiny_run(tmp_path, out="c"), "lr_schedule": {"name": "exp"}})


def test_training_continues_from_a_trained_pdnet(tmp_path, monkeypatch):
    """init = a PD-Net checkpoint: epoch 0 is that PD-Net exactly (Net, head and lambda, sigma,
    tau, theta), not a fresh Net + PD; another K is refused."""
    first = pdnet.train_pdnet(_tiny_run(tmp_path, epochs=1, out="p1"), progress=False)
    ck = tmp_path / "p1" / "best.pt"
    cfg = {**_tiny_run(tmp_path, epochs=1, out="p2"), "init": str(ck),
           "variational": {"lam": 1.0, "eps": 0.01, "ratio": 1.0}}  # ignored for a PD-Net init
    start = pdnet.build_pdnet(pdnet.load_train_config(cfg))
    saved = torch.load(ck, weights_only=False)["model"]
    got = start.state_dict()
    assert got.keys() == saved.keys() and all(torch.equal(got[k], saved[k]) for k in got)
    again = pdnet.train_pdnet(cfg, progress=False)
    assert again["history"][0]["val_MAE"] == pytest.approx(first["best"]["MAE"], rel=1e-9)
    assert again["best"]["MAE"] <= first["best"]["MAE"]
    with pytest.raises(ValueError, match="n_iter = 2"):
        pdnet.build_pdnet(pdnet.load_train_config({**cfg, "n_iter": 3}))
    # Table 3.5 and the card name the start as that PD-Net, not as an untrained Net + PD
    assert pdnet.starts_from_pdnet(str(ck)) and not pdnet.starts_from_pdnet(str(tmp_path / "net.pt"))
    metrics = {"RMSE": 1.0, "MAE": 0.5, "OL>1": 10.0, "OL>5": 1.0, "OL>10": 0.1}
    monkeypatch.setattr(pdnet, "_evaluate_model",
                        lambda m: {"noisy": {"mean": metrics}, "noise_free": {"mean": metrics}})
    tab = pdnet.run_table_3_5([cfg], tmp_path / "t.json", progress=False)
    assert set(tab["rows"]) == {"Start", "Both"}
    assert tab["rows"]["Start"]["val"]["MAE"] == pytest.approx(first["best"]["MAE"], rel=1e-9)
    assert tab["rows"]["Start"]["steps"] == 0
    pdnet.export_pdnet(tmp_path / "p2", name="cont", out_dir=tmp_path / "w")
    card = pdnet.write_pdnet_card(tmp_path / "w" / "cont.pt", tmp_path / "t.json", tmp_path / "c.md",
                                  command="x")
    assert "learned by" in card and "untrained" not in card and "| Start |" in card


def test_strategy_var_keeps_the_network(tmp_path):
    cfg = _tiny_run(tmp_path, strategy="var", epochs=1, out="v")
    pdnet.train_pdnet(cfg, progress=False)
    init = torch.load(tmp_path / "net.pt", weights_only=False)["model"]
    last = torch.load(tmp_path / "v" / "last.pt", weights_only=False)["model"]
    assert all(torch.equal(last["net." + k], v) for k, v in init.items())
    assert not torch.equal(last["variational.log_lam"],
                           torch.tensor(math.log(50.0), dtype=torch.float64))


def test_checkpoint_through_the_inference_api(tmp_path):
    """load_model/super_resolve take a PD-Net checkpoint; any size; a guide is refused."""
    cfg = _tiny_run(tmp_path, epochs=1, out="c")
    pdnet.train_pdnet(cfg, progress=False)
    model = inference.load_model(tmp_path / "c" / "best.pt")
    assert isinstance(model, PDNet) and model.factor == 2 and not model.training
    lr = np.random.default_rng(1).uniform(90, 160, (23, 31))
    y = inference.super_resolve(model, lr, 2)
    assert y.shape == (46, 62) and np.isfinite(y).all()
    # metres in, metres out: the value-range mapping is the Net's
    ym = inference.super_resolve(model, lr / 100.0, 2)
    assert ym.shape == (46, 62) and 0.5 < np.median(ym) < 2.0
    with pytest.raises(ValueError, match="guid"):
        inference.super_resolve(model, lr, 2, guide=np.zeros((46, 62)))
    with pytest.raises(ValueError, match="guid"):
        inference.super_resolve(MSRCNN(1, "d", factor=2, width=4), lr, 2, guide=np.zeros((46, 62)))
    with pytest.raises(ValueError, match="PD-Net"):
        pdnet.load_pdnet(tmp_path / "net.pt")


def test_bad_train_config(tmp_path):
    cfg = _tiny_run(tmp_path)
    for bad, match in ((("strategy", "all"), "strategy"), (("n_iter", 0), "n_iter"),
                       (("lr_var", 0.0), "lr_var"), (("epoch", 3), "unknown"),
                       (("out_dir", None), "out_dir")):
        with pytest.raises(ValueError, match=match):
            pdnet.load_train_config({**cfg, bad[0]: bad[1]})


def test_a_zero_weight_head_gets_no_gradient_and_head_bias_lets_it_learn():
    """d|f_r|/df_r is 0 at f_r = 0 in autograd: a head started at zero never trains."""
    x, t = torch.rand(2, 1, 6, 7), torch.rand(2, 1, 12, 14)
    for b0, moves in ((0.0, False), (1e-3, True)):
        model = _small(head_bias=b0)
        ((model(x) - t) ** 2).mean().backward()
        g = model.weight_head.weight.grad.abs().max()
        assert (g > 0) == moves, (b0, g)
    model = _small(head_bias=0.5)  # untrained: W = exp(-b0 / sigma_c) everywhere
    _, w = model.estimate(x)
    torch.testing.assert_close(w, torch.full_like(w, math.exp(-0.5)))
    with pytest.raises(ValueError, match="head_bias"):
        _small(head_bias=-1.0)
