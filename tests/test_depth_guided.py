"""Guided SR (§3.4.6): Guided Stage/Inverse Net, guided weights (Eq. 3.31), guided PD-Net, training."""
import numpy as np
import pytest
import torch

from thesislib.depth import guided, inference
from thesislib.depth.guided import (GuidedInverseNet, GuidedPDNet, GuidedStageNet, check_guide,
                                    from_unguided, guide_intensity, guided_parameter_count,
                                    guided_weights)
from thesislib.depth.networks import MSRCNN, bicubic, count_parameters
from thesislib.variational.nonlocal_grad import half_plane_offsets

ARCH = [(GuidedStageNet, 0), (GuidedStageNet, 3), (GuidedInverseNet, 1), (GuidedInverseNet, 3),
        (GuidedInverseNet, 5)]


@pytest.mark.parametrize("cls,n", ARCH)
@pytest.mark.parametrize("factor", [2, 4, 8, 16])
def test_shapes_and_documented_parameter_counts(cls, n, factor):
    torch.manual_seed(0)
    m = cls(n, factor, n=1, width=8, guide_width=4, local_mean=0)
    assert count_parameters(m) == guided_parameter_count(cls.name, n, factor, n=1, width=8,
                                                         guide_width=4)
    x, g = torch.randn(2, 1, 5, 6), torch.rand(2, 1, 5 * factor, 6 * factor)
    assert m(x, g).shape == (2, 1, 5 * factor, 6 * factor)


def test_parameter_count_of_the_shipped_widths():
    # P(MSRCNN(5,d,r), x4, w = 32) = 118,113 (the formula of networks.MSRCNN); +9 for GSN(0)
    p = count_parameters(MSRCNN(5, "d", True, 4, 32))
    assert count_parameters(GuidedStageNet(0, 4)) == p + 9
    c, w = 16, 32
    assert count_parameters(GuidedInverseNet(3, 4)) == p + 10 * c + 8 * (9 * c * c + c) \
        + 9 * c * w * 2 + 9 * c


@pytest.mark.parametrize("cls,n", ARCH)
def test_zero_last_layer_returns_bicubic_and_zero_fusion_returns_the_net(cls, n):
    torch.manual_seed(1)
    m = cls(n, 4, n=1, width=8, guide_width=4, local_mean=0)
    x, g = torch.randn(1, 1, 6, 7), torch.rand(1, 1, 24, 28)
    with torch.no_grad():
        for conv in (m.net.head, m.guide_head):
            conv.weight.zero_()
        m.net.head.bias.zero_()
        assert torch.allclose(m(x, g), bicubic(x, 4), atol=1e-6)
    net = MSRCNN(1, "d", True, 4, 8)
    torch.manual_seed(2)
    for p in m.parameters():  # random guidance weights, then from_unguided zeroes the fusion
        torch.nn.init.normal_(p, std=0.1)
    from_unguided(m, net)
    with torch.no_grad():
        assert torch.allclose(m(x, g), net(x), atol=1e-6)
        # ... and the guide then changes the output only through the (now trainable) fusion
        next(c for c in m.modules() if isinstance(c, torch.nn.Conv2d) and c.bias is None
             ).weight.normal_()
        assert not torch.allclose(m(x, g), net(x), atol=1e-3)


def test_inverse_net_uses_the_guide_at_every_resolution():
    """The gradient w.r.t. the guide flows through each fusion convolution (not only the head)."""
    torch.manual_seed(3)
    m = GuidedInverseNet(1, 4, n=1, width=8, guide_width=4, local_mean=0)
    x, g = torch.randn(1, 1, 6, 6), torch.rand(1, 1, 24, 24, requires_grad=True)
    G = m.pyramid(g)
    assert [t.shape[-1] for t in G] == [6, 12, 24]
    for k, conv in enumerate(m.fuse):
        with torch.no_grad():
            for c in m.fuse:
                c.weight.zero_()
            conv.weight.normal_()
        m.guide_head.weight.data.zero_()
        (gr,) = torch.autograd.grad(m(x, g).sum(), g)
        assert gr.abs().sum() > 0, k


def test_guide_intensity_and_check_guide():
    rgb = np.zeros((4, 5, 3), np.uint8)
    rgb[..., 1] = 255
    assert np.allclose(guide_intensity(rgb), 0.7152)
    assert np.allclose(guide_intensity(np.full((3, 3), 51, np.uint8)), 0.2)
    g = np.random.default_rng(0).uniform(0, 1, (8, 10))
    assert np.array_equal(check_guide(g, (8, 10), "f"), g)
    with pytest.raises(ValueError, match=r"high-resolution size \(8, 12\)"):
        check_guide(g, (8, 12), "f")
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        guide_intensity(g * 255.0)
    with pytest.raises(ValueError, match="shape"):
        guide_intensity(np.zeros((2, 3, 2)))


def test_guided_weights_follow_eq_3_31():
    torch.manual_seed(4)
    n = 3
    m = len(half_plane_offsets(n))
    fr = torch.randn(2, m, 6, 7)
    g = torch.rand(2, 1, 6, 7)
    w = guided_weights(fr, g, n, sigma_c=0.5, sigma_g=0.1)
    # an independent loop over the edges
    ref = torch.empty_like(w)
    for k, (di, dj) in enumerate(half_plane_offsets(n)):
        d = torch.zeros(2, 6, 7)
        for i in range(6):
            for j in range(7):
                if 0 <= i + di < 6 and 0 <= j + dj < 7:
                    d[:, i, j] = g[:, 0, i + di, j + dj] - g[:, 0, i, j]
        ref[:, k] = torch.exp(-fr[:, k].abs() / 0.5) * torch.exp(-d.abs() / 0.1)
    assert torch.allclose(w, ref, atol=1e-6)
    assert (w > 0).all() and (w <= 1).all()
    assert torch.allclose(guided_weights(None, torch.ones(1, 6, 7), n, sigma_g=0.1),
                          torch.ones(1, m, 6, 7))
    with pytest.raises(ValueError):
        guided_weights(None, g, n)
    with pytest.raises(ValueError, match="sigma"):
        guided_weights(fr, g, n, sigma_c=0.0)


def test_guided_pdnet_untrained_is_net_plus_guided_pd_and_large_lambda_is_the_net():
    torch.manual_seed(5)
    net = GuidedInverseNet(1, 2, n=1, width=8, guide_width=4, local_mean=0)
    pd = GuidedPDNet(net, n_iter=3, lam=50.0, sigma=0.1, tau=0.1, sigma_g=0.2)
    x, g = torch.randn(1, 1, 8, 8), torch.rand(1, 1, 16, 16)
    fd, w = pd.estimate(x, g)
    assert torch.allclose(w, guided_weights(None, g, 7, sigma_g=0.2))
    assert torch.allclose(pd(x, g), pd.variational(fd, w), atol=1e-6)
    big = GuidedPDNet(net, n_iter=3, lam=1e9, sigma=0.1, tau=0.1)
    with torch.no_grad():
        assert torch.allclose(big(x, g), net(x, g), atol=1e-4)
    with pytest.raises(TypeError, match="GuidedStageNet"):
        GuidedPDNet(MSRCNN(1, "d", True, 2, 4))
    with pytest.raises(ValueError, match="sigma_g"):
        GuidedPDNet(net, sigma_g=-1.0)


def test_bad_guide_tensors_and_n():
    m = GuidedStageNet(0, 2, n=1, width=4, guide_width=2, local_mean=0)
    x = torch.randn(1, 1, 5, 5)
    with pytest.raises(ValueError, match=r"\(1, 1, 10, 10\)"):
        m(x, torch.rand(1, 1, 10, 12))
    with pytest.raises(TypeError, match="guide"):
        m(x, np.zeros((1, 1, 10, 10)))
    with pytest.raises(ValueError, match="n_guide"):
        GuidedInverseNet(0, 2)
    with pytest.raises(ValueError, match="n_guide"):
        GuidedStageNet(-1, 2)


# --------------------------------------------------------------------------- training, API

def _tiny(tmp_path, out="run", epochs=2, pd=None, init=None, name="GuidedInverseNet"):
    rng = np.random.default_rng(0)
    files = []
    for i in range(3):
        yy, xx = np.mgrid[:80, :80]
        edge = xx > 30 + 10 * i
        d = 100.0 + 40.0 * edge + 0.2 * yy + rng.normal(0, 0.1, (80, 80))
        f = tmp_path / f"m{i}.npz"
        np.savez(f, depth=d, disparity=d, valid=np.ones_like(d, bool),
                 intensity=(0.3 + 0.4 * edge).astype(np.float32))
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
            "factor": 2, "train": files[:2], "val": files[2:],
            "loss": {"name": "huber", "eps": 0.04},
            "degradations": [{"method": "bicubic", "noise": None, "weight": 1.0}],
            "val_degradation": {"method": "bicubic", "noise": None},
            "scaling": {"offset": 145.0, "scale": 25.0, "train_range": [70.0, 220.0]},
            "out_dir": str(tmp_path / "unused")}
    return {"base": base, "init": str(init or ck), "batch_size": 2, "epochs": epochs,
            "model": {"name": name, "n_guide": 1, "guide_width": 2},
            "patches_per_map": 2, "patch_size": 32, "val_size": 64, "pd": pd,
            "out_dir": str(tmp_path / out)}


def test_guided_patches_are_aligned_with_the_depth_patches():
    from thesislib.depth.patches import make_patches
    rng = np.random.default_rng(1)
    d = rng.uniform(80, 200, (40, 50)).astype(np.float32)
    maps = [(d, np.ones_like(d, bool))]
    plain = make_patches(maps, range(4), epoch=0, seed=3, factor=2, per_map=4, size=16,
                         degradations=[{"method": "bicubic", "noise": None}])
    lr, hr, va, gd = make_patches(maps, range(4), epoch=0, seed=3, factor=2, per_map=4,
                                  size=16, degradations=[{"method": "bicubic", "noise": None}],
                                  guides=[d / 255.0])
    assert all(np.array_equal(a, b) for a, b in zip(plain, (lr, hr, va)))  # same draws
    assert np.allclose(gd, hr / 255.0)  # the guide patch is cut like the target
    with pytest.raises(ValueError, match="guides"):
        make_patches(maps, [0], epoch=0, seed=0, factor=2, size=16, guides=[d[:10]])


def test_training_resumes_and_the_checkpoint_goes_through_super_resolve(tmp_path):
    full = guided.train_guided(_tiny(tmp_path, out="a"), progress=False)
    guided.train_guided(_tiny(tmp_path, out="b"), progress=False, stop_after_epoch=1)
    again = guided.train_guided(_tiny(tmp_path, out="b"), progress=False)
    assert [r["epoch"] for r in again["history"]] == [0, 1, 2]
    a = torch.load(tmp_path / "a" / "last.pt", weights_only=False)["model"]
    b = torch.load(tmp_path / "b" / "last.pt", weights_only=False)["model"]
    assert all(torch.equal(a[k], b[k]) for k in a)
    # epoch 0 = the unguided Net exactly (zero fusion)
    h = full["history"]
    assert h[0]["steps"] == 0 and full["best"]["MAE"] == min(r["val_MAE"] for r in h)
    model = inference.load_model(tmp_path / "a" / "best.pt")
    assert isinstance(model, GuidedInverseNet) and model.takes_guide
    lr = np.random.default_rng(1).uniform(90, 160, (23, 31))
    g = np.random.default_rng(2).uniform(0, 1, (46, 62))
    y = inference.super_resolve(model, lr, 2, guide=g)
    assert y.shape == (46, 62) and np.isfinite(y).all()
    ye = inference.super_resolve(model, lr, 2, guide=(g * 255).astype(np.uint8), ensemble=True)
    assert ye.shape == (46, 62)
    with pytest.raises(ValueError, match=r"guide must have the high-resolution size \(46, 62\)"):
        inference.super_resolve(model, lr, 2, guide=g[:, :60])
    with pytest.raises(ValueError, match="needs"):
        inference.super_resolve(model, lr, 2)
    # guided PD-Net* from the guided checkpoint, one epoch, and through the API
    pd = {"n_iter": 2, "variational": {"lam": 50.0, "eps": 0.01, "ratio": 10.0},
          "sigma_g": 0.2}
    res = guided.train_guided(_tiny(tmp_path, out="pd", epochs=1, pd=pd,
                                    init=tmp_path / "a" / "best.pt"), progress=False)
    assert res["history"][1]["step_condition"] > 0
    pdm = inference.load_model(tmp_path / "pd" / "last.pt" if False else tmp_path / "pd" / "best.pt")
    assert isinstance(pdm, GuidedPDNet)
    assert inference.super_resolve(pdm, lr, 2, guide=g).shape == (46, 62)


def test_bad_config(tmp_path):
    cfg = _tiny(tmp_path)
    for bad, match in ((("lr_new", 0.0), "lr_new"), (("epoch", 3), "unknown"),
                       (("out_dir", None), "out_dir"),
                       (("model", {"name": "MSRCNN", "n_guide": 1}), "model.name")):
        with pytest.raises(ValueError, match=match):
            guided.load_guided_config({**cfg, bad[0]: bad[1]})
    with pytest.raises(ValueError, match="guided checkpoint"):
        guided.load_guided(tmp_path / "net.pt")


@pytest.mark.parametrize("cls,n", [(GuidedStageNet, 3), (GuidedInverseNet, 3)])
def test_from_the_shipped_net_reproduces_it_through_super_resolve(cls, n):
    """Fine-tuning starts at the shipped Net: same output for any guide, documented size."""
    net = inference.pretrained("net-x4")
    model = from_unguided(cls(n, 4), net).eval()
    assert count_parameters(model) == guided_parameter_count(cls.name, n, 4)
    rng = np.random.default_rng(7)
    lr = rng.uniform(80, 200, (30, 34))
    g = rng.uniform(0, 1, (120, 136))
    a = inference.super_resolve(net, lr, 4)
    b = inference.super_resolve(model, lr, 4, guide=g)
    assert np.abs(a - b).max() < 1e-9
    with pytest.raises(ValueError, match="misaligned"):
        inference.super_resolve(model, lr, 4, guide=g[:, 4:])
    with pytest.raises(ValueError, match="takes no guidance"):
        inference.super_resolve(net, lr, 4, guide=g)
    with pytest.raises(ValueError, match="same shape|does not match"):
        from_unguided(cls(n, 4, width=16), net)


def test_lr_net_zero_freezes_the_depth_part_and_trains_only_the_guide(tmp_path):
    cfg = {**_tiny(tmp_path, out="frozen", epochs=1), "lr_net": 0}
    guided.train_guided(cfg, progress=False)
    init = torch.load(tmp_path / "net.pt", weights_only=False)["model"]
    last = torch.load(tmp_path / "frozen" / "last.pt", weights_only=False)["model"]
    assert all(torch.equal(last[f"net.{k}"], v) for k, v in init.items())
    fusion = [k for k in last if k.startswith(("fuse.", "guide_head."))]
    assert fusion and all(last[k].abs().sum() > 0 for k in fusion)  # moved away from zero
    with pytest.raises(ValueError, match="lr_net"):
        guided.load_guided_config({**cfg, "lr_net": -1e-4})


def test_tables_and_card_of_a_finished_run(tmp_path):
    """The results file holds the Net (epoch 0, measured the same way) and the guided row."""
    cfg = _tiny(tmp_path, out="t", epochs=1)
    guided.train_guided(cfg, progress=False)
    out = tmp_path / "guided.json"
    res = guided.run_guided_tables({"Net*": cfg}, out, progress=False, scenes=("books",))
    assert set(res["rows"]) == {"Net", "Net*"} and res["factor"] == 2
    hist = guided.train_guided(cfg, progress=False)["history"]  # finished: nothing to do
    assert res["rows"]["Net"]["val"]["MAE"] == hist[0]["val_MAE"]
    assert res["rows"]["Net*"]["val"]["MAE"] == min(r["val_MAE"] for r in hist)
    assert set(res["rows"]["Net*"]["test"]["scenes"]) == {"books"}
    assert res["rows"]["Net*"]["params"] == guided_parameter_count(
        "GuidedInverseNet", 1, 2, n=1, width=4, guide_width=2)
    from thesislib.depth.experiments import export_weights
    w = export_weights(tmp_path / "t", "g", tmp_path / "w")["path"]
    text = guided.write_guided_card(w, out, tmp_path / "g.md", command="cmd", notes="small")
    assert "| Net* (ours) | noisy Middlebury |" in text and "epochs run: 1" in text
    assert (tmp_path / "g.md").read_text() == text


def test_edge_band_of_a_step_and_its_errors():
    t = np.zeros((8, 12))
    t[:, 6:] = 5.0                     # one vertical jump between columns 5 and 6
    b = guided.edge_band(t, radius=2)
    assert np.array_equal(b.any(0), np.isin(np.arange(12), range(3, 9)))
    assert b[:, 3:9].all() and b.sum() == 8 * 6  # columns 5, 6 and 2 on each side
    assert not guided.edge_band(t, jump=5.0).any()        # strictly larger than the jump
    v = np.ones_like(t, bool)
    v[:, 6] = False                    # the jump's right pixel invalid: no valid pair jumps
    assert not guided.edge_band(t, v, radius=0).any()
    with pytest.raises(ValueError, match="jump"):
        guided.edge_band(t, jump=0.0)
    with pytest.raises(ValueError, match="shape"):
        guided.edge_band(t, v[:, :5])


def _unseen_view(scene, size, view, seed):
    """A Middlebury 2005 view that is not in the benchmark, cropped to a multiple of 4, with its
    colour view as the guide and the benchmark's noise model on the x4 input."""
    from thesislib import data
    from thesislib.depth import degrade
    s = data.load_middlebury2005(scene, size=size, view=view)
    H, W = (np.array(s.disparity.shape) // 4) * 4
    t, v, g = s.disparity[:H, :W], s.valid[:H, :W], getattr(s, view)[:H, :W]
    lr = degrade(np.where(v, t, np.median(t[v])), 4, "benchmark", rng=seed, quantize=True)
    return t, v, g, lr


def test_shipped_guided_x4_on_a_map_it_never_saw():
    """Half-size Moebius (other size, half-size disparity units, 8-bit colour guide, holes)."""
    from thesislib.depth import evaluate, upsample
    try:
        model = inference.pretrained("guided-x4")
    except Exception as exc:  # pragma: no cover - before the weights are shipped
        pytest.skip(f"guided-x4 not shipped: {exc}")
    # the benchmark's noise model on half-size disparities (32-109 px: noisier than training)
    t, v, g, lr = _unseen_view("moebius", "half", "left", 0)
    H, W = t.shape
    est = inference.super_resolve(model, lr, 4, guide=g)
    assert est.shape == (H, W) and np.isfinite(est).all()
    bic = evaluate(upsample(lr, 4, "bicubic"), t, v)
    net = evaluate(inference.super_resolve(inference.pretrained("net-x4"), lr, 4), t, v)
    got = evaluate(est, t, v)
    assert got["MAE"] < 0.5 * bic["MAE"] and got["RMSE"] < 0.5 * bic["RMSE"]
    assert got["MAE"] < 1.1 * net["MAE"]  # measured: 2.08 against the Net's 2.13
    # in metres (value range far from the training range) the estimate scales back
    est_m = inference.super_resolve(model, lr / 100.0, 4, guide=g)
    assert np.median(np.abs(est_m * 100.0 - est)) < 0.2


def test_cli_builds_a_guided_pdnet_from_a_guided_checkpoint(tmp_path):
    """`python -m thesislib.depth.guided` (a __main__ copy of the module) with init = guided run."""
    import subprocess
    import sys

    import yaml
    guided.train_guided(_tiny(tmp_path, out="g", epochs=1), progress=False)
    pd = {"n_iter": 2, "variational": {"lam": 50.0, "eps": 0.01, "ratio": 10.0}, "sigma_g": 0.2}
    cfg = _tiny(tmp_path, out="pd0", epochs=0, pd=pd, init=tmp_path / "g" / "best.pt")
    (tmp_path / "pd.yaml").write_text(yaml.safe_dump(cfg))
    r = subprocess.run([sys.executable, "-m", "thesislib.depth.guided", "train", "--config",
                        str(tmp_path / "pd.yaml")], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    hist = __import__("json").loads((tmp_path / "pd0" / "history.json").read_text())["history"]
    assert [h["epoch"] for h in hist] == [0]  # epochs: 0 evaluates the untrained PD-Net* only
    assert isinstance(inference.load_model(tmp_path / "pd0" / "best.pt"), GuidedPDNet)


def test_guided_pdnet_trained_end_to_end_moves_every_part_at_its_rate_and_has_a_card(tmp_path):
    """PD-Net* (strategy Both): depth part, guidance, weight head and lambda..theta all train."""
    from thesislib.depth.experiments import export_weights
    guided.train_guided(_tiny(tmp_path, out="g", epochs=1), progress=False)
    pd = {"n_iter": 2, "variational": {"lam": 50.0, "eps": 0.01, "ratio": 10.0}, "sigma_g": 0.2,
          "head_bias": 1e-3}  # with 0 the head gets no gradient (d|x|/dx = 0 at 0): see below
    cfg = {**_tiny(tmp_path, out="pdb", epochs=1, pd=pd, init=tmp_path / "g" / "best.pt"),
           "lr_net": 1e-4, "lr_new": 2e-4, "lr_head": 1e-3, "lr_var": 1e-2}
    res = guided.train_guided(cfg, progress=False)
    start = guided.build_guided(guided.load_guided_config(cfg)).state_dict()
    state = torch.load(tmp_path / "pdb" / "last.pt", weights_only=False)
    last = state["model"]
    assert sorted(g["lr"] for g in state["optimizer"]["param_groups"]) == [1e-4, 2e-4, 1e-3, 1e-2]
    assert all(not torch.equal(last[k], v) for k, v in start.items()), \
        [k for k, v in start.items() if torch.equal(last[k], v)]
    assert res["history"][1]["lam"] != 50.0
    zero = {**cfg, "pd": {**pd, "head_bias": 0.0}, "out_dir": str(tmp_path / "pd0")}
    guided.train_guided(zero, progress=False)
    head0 = torch.load(tmp_path / "pd0" / "last.pt", weights_only=False)["model"]
    assert head0["weight_head.weight"].abs().max() == 0  # the pitfall head_bias avoids
    # lr_var 0 (Net only): the layer keeps its start setting, everything else trains
    frozen = {**cfg, "lr_var": 0, "out_dir": str(tmp_path / "pdn")}
    guided.train_guided(frozen, progress=False)
    netonly = torch.load(tmp_path / "pdn" / "last.pt", weights_only=False)["model"]
    for k, v in start.items():
        assert torch.equal(netonly[k], v) == k.startswith("variational."), k
    with pytest.raises(ValueError, match="lr_head"):
        guided.load_guided_config({**cfg, "lr_head": 0.0})
    out = tmp_path / "pd.json"
    tab = guided.run_guided_tables({"PD-Net*": cfg}, out, progress=False, scenes=("books",))
    assert set(tab["rows"]) == {"Net+PD*", "PD-Net*"}
    assert tab["rows"]["Net+PD*"]["val"]["MAE"] == res["history"][0]["val_MAE"]
    w = export_weights(tmp_path / "pdb", "pdg", tmp_path / "w")["path"]
    text = guided.write_guided_card(w, [out], tmp_path / "pdg.md", command="cmd")
    assert text.startswith("# pdg: PD-Net* = GuidedInverseNet(1) x2 + NLHuber_7-L2, K = 2")
    assert "| PD-Net* (ours) | noisy Middlebury |" in text
    assert "| PD-Net* (thesis, Table 3.10) | noisy Middlebury | 2.062 | 0.757 |" in text
    assert "weight head 0.001" in text and "sigma*tau*L^2" in text


def test_shipped_pdnet_guided_x4_verifies_and_works_on_a_view_it_never_saw():
    """pdnet-guided-x4: sha256 of the manifest, GuidedPDNet; Books third size, RIGHT view (size,
    view and disparity units not in the benchmark), benchmark noise: beats bicubic; wrong guide."""
    from thesislib import data
    from thesislib.depth import evaluate, upsample
    model = inference.pretrained("pdnet-guided-x4")
    entry = data.registry()["weights/pdnet-guided-x4.pt"]
    assert data.sha256_file(data.DATA_DIR / entry.name) == entry.sha256
    assert isinstance(model, GuidedPDNet) and model.takes_guide
    assert model.variational.n_iter == 10 and model.weight_head.weight.abs().max() > 0  # trained
    t, v, g, lr = _unseen_view("books", "third", "right", 1)
    H, W = t.shape
    est = inference.super_resolve(model, lr, 4, guide=g)
    assert est.shape == (H, W) and np.isfinite(est).all()
    bic = evaluate(upsample(lr, 4, "bicubic"), t, v)
    got = evaluate(est, t, v)
    # measured: MAE 2.37 / RMSE 3.29 px against bicubic's 11.11 / 14.93 (third-size disparities,
    # 20-74 px, are far noisier under the benchmark's noise model than the training range)
    assert got["MAE"] < 0.35 * bic["MAE"] and got["RMSE"] < 0.35 * bic["RMSE"], (got, bic)
    with pytest.raises(ValueError, match=r"guide must have the high-resolution size"):
        inference.super_resolve(model, lr, 4, guide=g[:-4])
    with pytest.raises(ValueError, match="needs"):
        inference.super_resolve(model, lr, 4)
