"""OctNetFusion (thesislib.fusion.octnetfusion): gradients through the whole coarse-to-fine pipeline,
the structure module against the numpy reference, teacher forcing, per-level outputs, bad input."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from torch.autograd import gradcheck
from torch.func import functional_call

from thesislib.fusion import octnetfusion as onf
from thesislib.octree import fast
from thesislib.octree import reference as ref


def sphere_tsdf(r: int, radius: float = 0.3, centre=(0.5, 0.5, 0.5), n: int = 1, dtype=torch.float32):
    """Exact sphere TSDF on the [0,1]^3 grid of r^3 voxels, divided by a 4-voxel truncation, (N, 1, r, r, r)."""
    g = (torch.arange(r, dtype=torch.float64) + 0.5) / r
    z, y, x = torch.meshgrid(g, g, g, indexing="ij")
    d = torch.sqrt((x - centre[0]) ** 2 + (y - centre[1]) ** 2 + (z - centre[2]) ** 2) - radius
    return (d / (4.0 / r)).clamp(-1, 1)[None, None].repeat(n, 1, 1, 1, 1).to(dtype)


def box_tsdf(r: int, half=(0.2, 0.25, 0.15), n: int = 1, dtype=torch.float32):
    """Exact TSDF of an axis-aligned box centred in [0,1]^3 (signed distance of a box), truncated, (N, 1, r, r, r)."""
    g = (torch.arange(r, dtype=torch.float64) + 0.5) / r - 0.5
    z, y, x = torch.meshgrid(g, g, g, indexing="ij")
    q = torch.stack([x.abs() - half[0], y.abs() - half[1], z.abs() - half[2]])
    d = q.clamp(min=0).norm(dim=0) + q.max(0).values.clamp(max=0)
    return (d / (4.0 / r)).clamp(-1, 1)[None, None].repeat(n, 1, 1, 1, 1).to(dtype)


def pyramid(fn, resolutions, **kw):
    return [fn(r, **kw) for r in resolutions]


def ref_chain(targets, tau=onf.TAU, kind="tsdf", threshold=0.0):
    """The teacher-forced structures computed on the numpy reference path only."""
    t0 = targets[0].numpy().astype(np.float64)
    n, r = t0.shape[0], t0.shape[2]
    s = ref.structure_from_finest_mask(np.ones((n, r, r, r), bool))
    out = [s]
    for t in targets[:-1]:
        o = ref.ten2oc(t.numpy().astype(np.float64), out[-1], "avg")
        out.append(ref.split_surface(ref.grid_unpool(o), tau, kind, threshold))
    return out


# ----------------------------------------------------------------------------- gradients
def test_gradcheck_whole_pipeline_float64():
    """d(outputs of both levels)/d(level-0 input, level-1 input, weights of both levels), dense + octree."""
    torch.manual_seed(0)
    res = (8, 16)
    m = onf.OctNetFusion(res, in_channels=1, width=2, depth=1).double()
    with torch.no_grad():       # He init zeroes the biases: a dead region then sits exactly on a ReLU kink
        for k, v in m.named_parameters():
            if k.endswith("bias"):
                v.uniform_(-0.5, 0.5)
    ts = pyramid(sphere_tsdf, res, dtype=torch.float64)
    base = [t + 0.3 * torch.randn_like(t) for t in ts]
    idx0 = torch.randperm(8 ** 3)[:5]
    idx1 = torch.randperm(16 ** 3)[:5]
    proj = [torch.randn(3, r ** 3, dtype=torch.float64) for r in res]
    names = ["levels.0.stem.conv.bias", "levels.1.body.enc.0.conv.bias", "levels.1.head.bias"]
    params = {k: v.detach().clone() for k, v in m.named_parameters()}

    def f(v0, v1, *ws):
        x0 = base[0].reshape(-1).index_add(0, idx0, v0).reshape(base[0].shape)
        x1 = base[1].reshape(-1).index_add(0, idx1, v1).reshape(base[1].shape)
        p = dict(params)
        p.update(zip(names, ws))
        out = functional_call(m, p, ([x0, x1], ts), dict(teacher_forcing=True))
        return torch.cat([proj[l] @ out.levels[l].dense.reshape(-1) for l in range(2)])

    args = [torch.zeros(5, dtype=torch.float64, requires_grad=True) for _ in range(2)]
    args += [params[k].clone().requires_grad_() for k in names]
    assert gradcheck(f, tuple(args), eps=1e-6, atol=1e-5)


def test_loss_gradient_reaches_every_parameter_of_the_run_levels():
    torch.manual_seed(1)
    res = (16, 32)
    m = onf.OctNetFusion(res, in_channels=2, width=2)
    ts = pyramid(box_tsdf, res, n=2)
    xs = [torch.cat([t, t.abs()], 1) + 0.1 * torch.randn(2, 2, *t.shape[2:]) for t in ts]
    out = m(xs, ts, teacher_forcing=True)
    m.loss(out, ts).backward()
    for k, p in m.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all() and p.grad.abs().sum() > 0, k
    # a one-level (stage 1) run touches level 0 only
    m.zero_grad(set_to_none=True)
    out = m(xs, ts, teacher_forcing=True, n_levels=1)
    assert len(out.levels) == 1
    m.loss(out, ts).backward()
    assert all(p.grad is None for k, p in m.named_parameters() if k.startswith("levels.1."))


def test_l1_loss_is_the_mean_absolute_error_per_level_summed():
    torch.manual_seed(2)
    res = (16, 32)
    m = onf.OctNetFusion(res, width=2)
    ts = pyramid(sphere_tsdf, res)
    out = m.predict([t + 0.2 for t in ts])
    want = sum(float((out.levels[l].dense - ts[l]).abs().mean()) for l in range(2))
    assert float(m.loss(out, ts)) == pytest.approx(want, rel=1e-6)
    assert float(m.loss(out, ts, levels=[1])) == pytest.approx(float((out.levels[1].dense - ts[1]).abs().mean()),
                                                                  rel=1e-6)


def test_occupancy_variant_bce_and_split_on_probabilities():
    torch.manual_seed(3)
    res = (16, 32)
    m = onf.OctNetFusion(res, width=2, output="occupancy", tau=1.0)
    occ = [(t < 0).float() for t in pyramid(sphere_tsdf, res)]
    out = m(occ, occ, teacher_forcing=True)
    loss = m.loss(out, occ)
    want = sum(float(torch.nn.functional.binary_cross_entropy(torch.sigmoid(out.levels[l].dense.detach()), occ[l]))
               for l in range(2))
    assert float(loss.detach()) == pytest.approx(want, rel=1e-5)
    loss.backward()
    chain = ref_chain(occ, 1.0, "occupancy", 0.5)
    assert np.array_equal(out.levels[1].octree.trees.numpy(), chain[1].trees)


# ----------------------------------------------------------------------------- structure module
def test_teacher_forcing_uses_exactly_the_ground_truth_structure():
    torch.manual_seed(4)
    res = (16, 32, 64)
    m = onf.OctNetFusion(res, width=2)
    ts = pyramid(box_tsdf, res, n=2)
    chain = ref_chain(ts)
    for seed in (0, 1):
        torch.manual_seed(seed)
        xs = [torch.randn_like(t) for t in ts]          # any input: the structure is the GT's
        out = m(xs, ts, teacher_forcing=True)
        for l in range(3):
            assert out.levels[l].octree.grid == tuple(int(g) for g in chain[l].grid)
            assert np.array_equal(out.levels[l].octree.trees.numpy(), chain[l].trees), l
            assert out.levels[l].teacher_forced == (l > 0)
    # the GT structure keeps the whole non-truncated band near the surface at the finest level
    for l in (1, 2):
        sizes = ref.leaf_sizes(chain[l])[ref.leaf_index_map(chain[l])]
        near = ts[l][:, 0].numpy() ** 2 < 0.25 ** 2                 # within 1 voxel of the surface
        assert near.any() and (sizes[near] == 1).all()
        assert ref.leaf_sizes(chain[l]).max() > 1                   # and is not dense elsewhere


def test_test_time_structure_is_split_surface_of_the_prediction_fast_equals_reference():
    torch.manual_seed(5)
    res = (16, 32, 64)
    m = onf.OctNetFusion(res, width=2, depth=2)
    ts = pyramid(sphere_tsdf, res)
    xs = [t + 0.1 * torch.randn_like(t) for t in ts]
    opt = torch.optim.Adam(m.parameters(), lr=1e-2)
    for _ in range(4):                      # a few steps: the prediction gets a surface
        opt.zero_grad()
        out = m(xs, ts, teacher_forcing=True, n_levels=2)
        m.loss(out, ts).backward()
        opt.step()
    out = m.predict(xs)
    assert not out.levels[1].teacher_forced
    n_split = 0
    for l in (1, 2):
        prev = out.levels[l - 1].octree
        r_prev = fast.to_reference(prev)
        want = ref.split_surface(ref.grid_unpool(r_prev.with_data(r_prev.data.astype(np.float32))), m.tau, "tsdf")
        got = out.levels[l].octree
        assert np.array_equal(got.trees.numpy(), want.trees), l
        pred = out.levels[l - 1].dense
        assert (pred < 0).any() and (pred >= 0).any()           # a real surface was split
        n_split += int((fast.leaf_sizes(got) == 1).sum())
        # and the fast split_surface agrees with the reference on this very prediction
        up = fast.grid_unpool(prev.with_data(prev.data.detach().float().contiguous()))
        assert np.array_equal(fast.split_surface(up, m.tau, "tsdf").trees.numpy(),
                              ref.split_surface(fast.to_reference(up), m.tau, "tsdf").trees)
    assert n_split > 0


@pytest.mark.parametrize("tau", [0.0, 1.5, 4.0])
def test_next_structure_matches_the_reference_on_noisy_tsdfs(tau):
    rng = torch.Generator().manual_seed(6)
    t = box_tsdf(32, n=2) + 0.3 * torch.randn(2, 1, 32, 32, 32, generator=rng)
    s = onf.full_structure(2, 32)
    got = onf.next_structure(t, s, tau)
    want = ref.split_surface(ref.grid_unpool(ref.ten2oc(t.numpy(), fast.to_reference(s), "avg")), tau, "tsdf")
    assert got.grid == (2, 8, 8, 8)
    assert np.array_equal(got.trees.numpy(), want.trees)
    # a refinement: no cell of S_{l+1} is coarser than its unpooled cell of S_l (all size-2 here)
    assert int(fast.leaf_sizes(got).max()) <= 2


def test_per_level_outputs_have_the_right_structure():
    torch.manual_seed(7)
    res = (16, 32, 64)
    m = onf.OctNetFusion(res, width=2)
    ts = pyramid(sphere_tsdf, res, n=2, radius=0.25)
    out = m(ts, ts, teacher_forcing=True)
    assert [lv.resolution for lv in out.levels] == list(res)
    for l, lv in enumerate(out.levels):
        r = res[l]
        assert lv.octree.grid == (2, r // 8, r // 8, r // 8)
        assert tuple(lv.dense.shape) == (2, 1, r, r, r)
        assert lv.octree.channels == 1
        assert torch.equal(fast.to_dense(lv.octree.with_data(lv.octree.data.detach())), lv.dense.detach())
        lv.octree.validate()
    st = [onf.structure_stats(lv.octree) for lv in out.levels]
    assert st[0]["ratio"] == 1.0 and st[0]["cells"][1] == 2 * 16 ** 3      # level 0 fully split
    assert st[2]["ratio"] < st[1]["ratio"] < 1.0                            # sparser with resolution
    # S_l refines unpool(S_{l-1}): every voxel's cell is at most twice its cell one level up
    for l in (1, 2):
        a = ref.leaf_sizes(fast.to_reference(out.levels[l - 1].octree))[
            ref.leaf_index_map(fast.to_reference(out.levels[l - 1].octree))]
        b = ref.leaf_sizes(fast.to_reference(out.levels[l].octree))[
            ref.leaf_index_map(fast.to_reference(out.levels[l].octree))]
        up = a.repeat(2, 1).repeat(2, 2).repeat(2, 3)
        assert (b <= np.minimum(2 * up, 8)).all()
    assert out.final is out.levels[-1]


def test_init_level_from_previous_copies_the_weights():
    torch.manual_seed(8)
    m = onf.OctNetFusion((16, 32, 64), in_channels=3, width=2)
    m.init_level_from_previous(1)
    a, b = m.levels[0].state_dict(), m.levels[1].state_dict()
    for k in a:
        if k == "stem.conv.weight":
            assert torch.equal(b[k][:, :3], a[k]) and b[k].shape[1] == 3 + 2
        else:
            assert torch.equal(a[k], b[k]), k
    m.init_level_from_previous(2)
    assert all(torch.equal(v, m.levels[2].state_dict()[k]) for k, v in m.levels[1].state_dict().items())
    # the dense level and the octree level with equal weights compute the same function on a dense grid
    twin = onf.FusionLevel(5, 2, octree=False, depth=2)
    twin.load_state_dict(m.levels[1].state_dict())
    x = torch.randn(1, 5, 32, 32, 32)
    s = onf.full_structure(1, 32)
    _, r_oct = m.levels[1](fast.ten2oc(x, s))
    _, r_dense = twin(x)
    assert torch.allclose(fast.to_dense(r_oct.with_data(r_oct.data.detach())), r_dense.detach(), atol=1e-4)


# ----------------------------------------------------------------------------- bad input
def test_bad_input_errors_name_the_argument():
    m = onf.OctNetFusion((16, 32), width=2)
    ts = pyramid(sphere_tsdf, (16, 32))
    with pytest.raises(ValueError, match="inputs needs one tensor per level"):
        m([ts[0]])
    with pytest.raises(ValueError, match=r"inputs\[1\] has resolution 16, expected 32"):
        m([ts[0], ts[0]])
    with pytest.raises(ValueError, match=r"inputs\[0\] needs 1 channels, got 2"):
        m([ts[0].repeat(1, 2, 1, 1, 1), ts[1]])
    with pytest.raises(ValueError, match=r"inputs\[1\] has batch size 2, expected 1"):
        m([ts[0], ts[1].repeat(2, 1, 1, 1, 1)])
    bad = ts[1].clone()
    bad[0, 0, 3, 3, 3] = float("nan")
    with pytest.raises(ValueError, match=r"inputs\[1\] contains NaN or inf"):
        m([ts[0], bad])
    with pytest.raises(ValueError, match="teacher_forcing needs the targets"):
        m(ts, None, teacher_forcing=True)
    with pytest.raises(TypeError, match=r"inputs\[0\] must be a torch.Tensor"):
        m([ts[0].numpy(), ts[1]])
    with pytest.raises(ValueError, match="n_levels must be <= 2"):
        m(ts, n_levels=3)
    with pytest.raises(ValueError, match="twice the previous"):
        onf.OctNetFusion((16, 64))
    with pytest.raises(ValueError, match="not divisible by 2\\^depth"):
        onf.OctNetFusion((8, 16), depth=2)
    with pytest.raises(ValueError, match="output must be one of"):
        onf.OctNetFusion((16, 32), output="sdf")
    with pytest.raises(ValueError, match="tau must be >= 0"):
        onf.next_structure(ts[0], onf.full_structure(1, 16), -1.0)
    with pytest.raises(ValueError, match="values has resolution 32, expected 16"):
        onf.next_structure(ts[1], onf.full_structure(1, 16))
    with pytest.raises(ValueError, match="multiple of 8"):
        onf.full_structure(1, 12)


# ----------------------------------------------------------------------------- training (thesislib.fusion.train)
def test_analytic_samples_targets_are_exact_truncated_distances():
    from thesislib.fusion import train as tr

    s = tr.analytic_samples(2, (16, 32), seed=3)
    assert [x.shape for x in s[0]["inputs"]] == [(1, 16, 16, 16), (1, 32, 32, 32)]
    for smp in s:
        t = smp["targets"][1][0]
        assert t.min() == -1 and t.max() == 1                  # truncated inside and outside
        # |grad T| = 1 / truncation (voxel units) inside the band: exact distances
        band = t.abs() < 0.5
        gz = (t[2:, 1:-1, 1:-1] - t[:-2, 1:-1, 1:-1]) / 2
        gy = (t[1:-1, 2:, 1:-1] - t[1:-1, :-2, 1:-1]) / 2
        gx = (t[1:-1, 1:-1, 2:] - t[1:-1, 1:-1, :-2]) / 2
        g = torch.sqrt(gx ** 2 + gy ** 2 + gz ** 2)[band[1:-1, 1:-1, 1:-1]]
        assert abs(float(g.median()) - 0.25) < 0.01
        assert (smp["inputs"][1] == -1).float().mean() > (smp["targets"][1] == -1).float().mean()  # unobserved


def test_normalize_encoding_units_and_errors():
    from thesislib.fusion import train as tr

    x = torch.tensor([-0.8, -0.2, 0.0, 0.1, 0.5]).reshape(1, 5, 1, 1)
    assert torch.allclose(tr.normalize_encoding(x, "tsdf", 0.4), torch.tensor([-1, -0.5, 0, 0.25, 1.0]).reshape(x.shape))
    h = torch.zeros(10, 1, 1, 2)
    h[2, 0, 0, 0], h[3, 0, 0, 0] = 1.0, 3.0
    hn = tr.normalize_encoding(h, "hist", 0.4)
    assert float(hn[:, 0, 0, 0].sum()) == pytest.approx(1.0) and float(hn[:, 0, 0, 1].sum()) == 0.0
    with pytest.raises(ValueError, match="x needs shape \\(10, R, R, R\\)"):
        tr.normalize_encoding(x, "hist", 0.4)
    with pytest.raises(ValueError, match="encoding must be one of"):
        tr.normalize_encoding(x, "sdf", 0.4)


def test_stage_wise_training_resumes_to_the_same_weights(tmp_path):
    from thesislib.fusion import train as tr

    samples = tr.analytic_samples(4, (16, 32), seed=1)
    cfg = dict(levels=[16, 32], width=1, depth=2, epochs=[1, 1], batch=2, lr=1e-3, data="analytic", ckpt_every=1)
    full, st = tr.train(tr.FusionTrainConfig(**cfg), samples, tmp_path / "a", progress=False)
    assert st["steps"] == 4 and [h["stage"] for h in st["history"]] == [1, 2]
    part, st2 = tr.train(tr.FusionTrainConfig(max_steps=3, **cfg), samples, tmp_path / "b", progress=False)
    assert st2["steps"] == 3
    resumed, st3 = tr.train(tr.FusionTrainConfig(**cfg), samples, tmp_path / "b", progress=False)
    assert st3["steps"] == 4
    for k, v in full.state_dict().items():
        assert torch.allclose(v, resumed.state_dict()[k], atol=1e-6), k
    path = tmp_path / "w.pt"
    sha = tr.save_weights(full, tr.FusionTrainConfig(**cfg), st, path)
    assert len(sha) == 64
    back = tr.load_weights(path)
    assert all(torch.equal(v, back.state_dict()[k]) for k, v in full.state_dict().items())
    res = tr.evaluate(back, samples[:2], truncation_m=1.0)
    assert res["n_shapes"] == 2 and 0 <= res["iou"] <= 1 and res["mae"] > 0 and 0 < res["leaf_ratio"] <= 1


def test_fuse_returns_a_clipped_tsdf_in_metres_on_any_reachable_pyramid():
    import trimesh

    from thesislib.fusion import grid, views

    torch.manual_seed(9)
    m = onf.OctNetFusion((8, 16), width=1, depth=1).eval()
    m.train_config = {"encoding": "tsdf"}
    with torch.no_grad():
        m.levels[1].head.bias.fill_(3.0)                 # far outside [-1, 1] before the clip
    cams = views.sphere_cameras(2, fx=40.0, fy=40.0, cx=31.5, cy=23.5, width=64, height=48)
    mesh = grid.normalize_mesh(trimesh.creation.icosphere(2))
    depths = views.render_depths(mesh, cams)
    for r in (16, 32):                                   # the trained pyramid and the shifted one
        f = onf.fuse(depths, cams, r, model=m)
        assert f.shape == (r, r, r) and f.dtype == torch.float64
        tau = grid.truncation(r)
        assert float(f.abs().max()) <= tau + 1e-9
        assert float(f.max()) == pytest.approx(tau)      # the clip is active
    r = m.reconstruction(torch.tensor([-3.0, -0.5, 0.2, 7.0]))
    assert torch.equal(r, torch.tensor([-1.0, -0.5, 0.2, 1.0]))
    with pytest.raises(ValueError, match="resolution"):
        onf.fuse(depths, cams, 12, model=m)


def test_fuse_levels_is_fuse_with_every_level_and_predicted_structures():
    import trimesh

    from thesislib.fusion import grid, views

    torch.manual_seed(4)
    m = onf.OctNetFusion((8, 16), width=2, depth=1).eval()
    m.train_config = {"encoding": "tsdf"}
    cams = views.sphere_cameras(3, fx=40.0, fy=40.0, cx=31.5, cy=23.5, width=64, height=48)
    depths = views.render_depths(grid.normalize_mesh(trimesh.creation.icosphere(2)), cams)
    net, out = onf.fuse_levels(depths, cams, 32, model=m)
    assert net.resolutions == (16, 32) and [lv.resolution for lv in out.levels] == [16, 32]
    assert torch.equal(net.state_dict()["levels.1.head.weight"], m.state_dict()["levels.1.head.weight"])
    f = onf.fuse(depths, cams, 32, model=m)
    assert torch.equal(f, net.reconstruction(out.final.dense[0, 0]).double() * grid.truncation(32))
    # the finest structure is the split of the unpooled level-0 prediction (test time, no teacher)
    s = onf.next_structure(out.levels[0].dense, out.levels[0].octree, m.tau)
    assert torch.equal(s.trees, out.levels[1].octree.trees)
    with pytest.raises(ValueError, match="resolution: 8 is not reachable"):
        onf.fuse_levels(depths, cams, 8, model=m)


@pytest.mark.parametrize("tau", [0.0, 1.0, 1.5, 2.0 ** 0.5, 3.0, 4.0, 4.7])
def test_surface_band_without_a_distance_transform_is_the_reference_band(tau):
    rng = np.random.default_rng(int(tau * 10))
    for kind, thr in (("tsdf", 0.0), ("occupancy", 0.5)):
        v = rng.normal(0, 1, (2, 16, 16, 24)).cumsum(axis=3) * 0.3        # smooth-ish fields with surfaces
        v[1] = 1.0                                                          # a sample without a surface
        got = onf._surface_band(v, tau, kind, thr)
        want = ref.surface_band(v, tau, kind, thr)
        assert np.array_equal(got, want), (kind, tau)
        assert not got[1].any()


def test_lr_at_is_constant_or_a_cosine_from_lr_to_lr_min():
    from thesislib.fusion import train as tr

    c = tr.FusionTrainConfig(lr=1e-3)
    assert [tr.lr_at(c, s, 7) for s in range(7)] == [1e-3] * 7
    c = tr.FusionTrainConfig(lr=1e-3, lr_min=1e-5, lr_schedule="cosine")
    lrs = [tr.lr_at(c, s, 10) for s in range(10)]
    assert lrs[0] == pytest.approx(1e-3) and lrs[5] == pytest.approx((1e-3 + 1e-5) / 2)
    assert all(a > b for a, b in zip(lrs, lrs[1:])) and lrs[-1] > 1e-5
    # symmetric about the midpoint: eta_s + eta_{S-s} = eta + eta_min
    assert all(lrs[s] + lrs[10 - s] == pytest.approx(1e-3 + 1e-5) for s in range(1, 10))
    with pytest.raises(ValueError, match="step must be in"):
        tr.lr_at(c, 10, 10)
    # warm-up: linear to eta over W steps, then the cosine over the remaining S - W
    w = tr.FusionTrainConfig(lr=1e-3, lr_min=1e-5, lr_schedule="cosine", lr_warmup=4)
    assert [tr.lr_at(w, s, 14) for s in range(4)] == pytest.approx([2.5e-4, 5e-4, 7.5e-4, 1e-3])
    assert [tr.lr_at(w, 4 + s, 14) for s in range(10)] == pytest.approx(lrs)
    assert tr.lr_at(tr.FusionTrainConfig(lr=1e-3, lr_warmup=2), 5, 7) == 1e-3
    with pytest.raises(ValueError, match="lr_schedule"):
        tr.FusionTrainConfig(lr_schedule="step")
    with pytest.raises(ValueError, match="lr_min"):
        tr.FusionTrainConfig(lr=1e-4, lr_min=1e-3)


def test_holdout_split_keeps_the_last_shapes_of_each_class(tmp_path):
    from thesislib.fusion import train as tr

    files = [tmp_path / c / f"{c}_{i:04d}.pt" for c in ("chair", "desk") for i in range(1, 6)]
    t, v = tr.holdout_split(files, 2)
    assert [f.stem for f in v] == ["chair_0004", "chair_0005", "desk_0004", "desk_0005"]
    assert sorted(t + v) == sorted(files) and not set(t) & set(v)
    assert tr.holdout_split(files, 0) == (files, [])
    t3, v3 = tr.holdout_split(files, 1, per_class=3)
    assert [f.stem for f in v3] == ["chair_0003", "desk_0003"] and len(t3) == 4
    with pytest.raises(ValueError, match="would leave none"):
        tr.holdout_split(files, 5)


def test_fine_tuning_with_schedule_and_selection_resumes_exactly(tmp_path):
    from thesislib.fusion import train as tr

    samples = tr.analytic_samples(4, (16, 32), seed=1)
    val = tr.analytic_samples(2, (16, 32), seed=7)
    base = dict(levels=[16, 32], width=1, depth=2, batch=2, lr=1e-2, data="analytic", ckpt_every=1)
    start, st0 = tr.train(tr.FusionTrainConfig(epochs=[1, 1], **base), samples, tmp_path / "s", progress=False)
    w0 = tmp_path / "w0.pt"
    tr.save_weights(start, tr.FusionTrainConfig(epochs=[1, 1], **base), st0, w0)
    cfg = dict(base, epochs=[0, 3], lr_schedule="cosine", lr_min=1e-4, init_from=str(w0), n_val=2)
    # starting from trained weights: stage 2 does not copy level 0 into level 1
    m0 = tr.build_model(tr.FusionTrainConfig(**cfg))
    assert all(torch.equal(v, start.state_dict()[k]) for k, v in m0.state_dict().items())
    full, st = tr.train(tr.FusionTrainConfig(**cfg), samples, tmp_path / "a", progress=False, val_samples=val)
    vals = [h["val_mae"] for h in st["history"]]
    assert st["steps"] == 6 and len(vals) == 3
    assert st["best"]["val_mae"] == min(vals) and st["best"]["epoch"] == 1 + int(np.argmin(vals))
    assert tr.evaluate(full, val)["mae"] == pytest.approx(min(vals), rel=1e-9)   # the selected weights
    tr.train(tr.FusionTrainConfig(max_steps=3, **cfg), samples, tmp_path / "b", progress=False, val_samples=val)
    resumed, st3 = tr.train(tr.FusionTrainConfig(**cfg), samples, tmp_path / "b", progress=False, val_samples=val)
    assert st3["best"] == st["best"]
    for k, v in full.state_dict().items():
        assert torch.allclose(v, resumed.state_dict()[k], atol=1e-6), k
    with pytest.raises(ValueError, match="init_from"):
        tr.build_model(tr.FusionTrainConfig(**dict(cfg, width=2)))
