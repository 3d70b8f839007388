"""thesislib.fusion.robustness (Tables 4.4, 4.6, 4.8): its per-sample evaluation is evaluate_mesh on the
same inputs, and the views/noise run resumes, checks the baselines and refuses a changed baselines file."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch
import trimesh

from thesislib.fusion import baselines as BL
from thesislib.fusion import dataset as DS
from thesislib.fusion import evaluate as EV
from thesislib.fusion import robustness as RB


@pytest.fixture(scope="module")
def box_sample(tmp_path_factory):
    """A 1.0 x 0.6 x 0.3 box as a dataset file at 32^3 (ground truth from 12 small views: fast)."""
    mp = pytest.MonkeyPatch()
    mp.setattr(EV, "ground_truth", _small_gt)
    box = trimesh.creation.box((1.0, 0.6, 0.3))
    box.apply_transform(trimesh.transformations.rotation_matrix(0.4, [0, 0, 1]))
    root = tmp_path_factory.mktemp("fusion")
    path = DS.sample_path(root, "test", "box", "box_0001")
    DS._save_atomic(DS.build_sample(box, name="box_0001", cls="box", split="test", resolutions=(32,)), path)
    yield box, root, path, mp
    mp.undo()


_GT = EV.ground_truth


def _small_gt(world, res):
    return _GT(world, res, n_views=12, scale=0.25)


def test_evaluate_sample_is_evaluate_mesh_on_the_same_inputs(box_sample, monkeypatch):
    """Same views, same noise draws, same ground truth: the three methods score as evaluate_mesh with the
    sample's seed (up to the float32 storage of the ground truth)."""
    box, _, path, _ = box_sample
    s = DS.load_sample(path)
    torch.manual_seed(0)
    got = RB.evaluate_sample(s, 32, 2, 0.01, lam=1.0, n_iter=20)
    assert set(got) == set(RB.METHODS)
    monkeypatch.setitem(EV.METHODS, "tvl1-20", lambda d, c, r: BL.fuse_sample(d, c, r, 1.0, 20)["tvl1"])
    for m, name in (("volfus", "volfus"), ("tvl1", "tvl1-20"), ("octnetfusion", "octnetfusion")):
        ref = EV.evaluate_mesh(box, name, resolution=32, n_views=2, sigma=0.01, seed=s["meta"]["sample_seed"])
        np.testing.assert_allclose(got[m], [ref["mae"], ref["rmse"], ref["iou"]], rtol=1e-5, atol=1e-6, err_msg=m)
    # the network differs from VolFus on these inputs (the rows are not copies of one another)
    assert got["octnetfusion"][0] != got["volfus"][0]


def test_views_noise_run_checks_the_baselines_resumes_and_refuses_other_baselines(box_sample, tmp_path, monkeypatch):
    _, root, path, _ = box_sample
    s = DS.load_sample(path)
    rows = {f"32|volfus|{n},{sg}": RB.evaluate_sample(s, 32, n, sg, None, ("volfus",))["volfus"]
            for n, sg in BL.settings()}
    bl = {"per_shape": {"box_0001": {"cls": "box", "metrics": rows}},
          "settings": {"resolutions": [32], "n_iter": 20}, "tuning": {"32": {"lambda": 1.0}}}
    bl_path, out = tmp_path / "baselines.json", tmp_path / "onf.json"
    bl_path.write_text(json.dumps(bl))
    st = RB.run_views_noise(bl_path, out, root, log=lambda *_: None)
    assert st["baseline_check"]["max_abs_diff"] < 1e-9              # VolFus recomputed = the stored rows
    onf = st["summary"]["32"]["octnetfusion"]
    assert set(onf) == {f"{n},{sg}" for n, sg in BL.settings()}
    assert all(v[3] == 1 for v in onf.values()) and "tvl1" not in st["summary"]["32"]
    # more views, lower VolFus error on a box (the baseline rows behave as Table 4.4 says)
    vf = st["summary"]["32"]["volfus"]
    assert vf["1,0.02"][0] > vf["6,0.02"][0]
    monkeypatch.setattr(RB, "evaluate_sample", lambda *a, **k: pytest.fail("resumed run recomputed a shape"))
    assert RB.run_views_noise(bl_path, out, root, log=lambda *_: None)["per_shape"] == st["per_shape"]
    bl["settings"]["n_iter"] = 21
    bl_path.write_text(json.dumps(bl))
    with pytest.raises(ValueError, match="other baselines_sha256"):
        RB.run_views_noise(bl_path, out, root, log=lambda *_: None)


def test_categories_refuses_a_training_class():
    with pytest.raises(ValueError, match="used to train"):
        RB.run_categories(classes=("monitor", "chair"))


def test_derive_sample_at_the_stored_setting_reproduces_the_stored_inputs(box_sample):
    """Re-encoding the stored renders at the dataset's own (4, 0.02) gives the builder's inputs bit for bit;
    another setting changes the inputs and the meta, not the ground truth."""
    _, _, path, _ = box_sample
    raw = torch.load(path, weights_only=True)
    same = RB.derive_sample(raw, 4, 0.02)
    for r, encs in raw["inputs"].items():
        for e, o in encs.items():
            for k in ("trees", "data"):
                assert torch.equal(torch.as_tensor(same["inputs"][r][e][k]), torch.as_tensor(o[k])), (r, e, k)
    two = RB.derive_sample(raw, 2, 0.02)
    assert two["meta"]["n_views"] == 2 and len(two["meta"]["input_views"]) == 2
    assert set(two["meta"]["input_views"]) < set(raw["meta"]["input_views"])       # nested views
    assert not torch.equal(torch.as_tensor(two["inputs"][32]["tsdf"]["data"]),
                           torch.as_tensor(raw["inputs"][32]["tsdf"]["data"]))
    assert two["target"] is raw["target"]


def _random_weights(path, seed):
    """An untrained 16^3 -> 32^3 network (width 2) as a weights file of train.save_weights."""
    from thesislib.fusion import octnetfusion as ONF
    from thesislib.fusion import train as TR

    torch.manual_seed(seed)
    net = ONF.OctNetFusion((16, 32), in_channels=1, width=2, depth=2)
    cfg = TR.FusionTrainConfig(levels=[16, 32], width=2, depth=2, epochs=[0, 0], seed=seed, data="analytic")
    TR.save_weights(net, cfg, {"history": [], "elapsed": 0.0, "steps": 0}, path)
    return TR.load_weights(path)


def test_categories_weights_reach_the_network_and_a_file_of_other_weights_is_refused(box_sample, tmp_path,
                                                                                     monkeypatch):
    """``categories --weights W`` scores the network of W (not the shipped one) on the seen shape, records W's
    sha256, resumes without recomputing, and refuses to resume a file computed with other (or the shipped)
    weights."""
    from thesislib import data as D

    _, root, path, _ = box_sample
    bl = {"per_shape": {"box_0001": {"cls": "box", "metrics": {}}},               # the sample stores 32^3 only
          "settings": {"resolutions": [32, 64], "n_iter": 5}, "tuning": {"32": {"lambda": 1.0}, "64": {"lambda": 2.0}}}
    bl_path, out, unseen = tmp_path / "baselines.json", tmp_path / "cat.json", tmp_path / "unseen"
    bl_path.write_text(json.dumps(bl))
    built = []
    monkeypatch.setattr(RB._ds, "build", lambda classes, n_train, n_test, res, **k: built.append((list(classes), list(res), k["root"])) or 0)
    w, w2 = tmp_path / "net-a.pt", tmp_path / "net-b.pt"
    net, _ = _random_weights(w, 1), _random_weights(w2, 2)
    threads = torch.get_num_threads()
    try:                                                         # through the CLI, as tools/ runs it
        assert RB.main(["categories", "--weights", str(w), "--res", "32", "--out", str(out), "--baselines",
                        str(bl_path), "--root", str(root), "--unseen-root", str(unseen), "--classes", "bed",
                        "--n-test", "1", "--threads", str(threads)]) == 0
    finally:
        torch.set_num_threads(threads)
    assert built == [(["bed"], [32, 64], unseen)]          # the unseen cache keeps every resolution of the baselines
    st = json.loads(out.read_text())
    assert list(st["settings"]["weights"]) == ["32"] and st["settings"]["weights"]["32"]["name"] == "net-a"
    assert st["settings"]["weights"]["32"]["sha256"] == D.sha256_file(w)
    assert "net-a.pt" in st["settings"]["note"] and "--weights" in st["settings"]["command"]
    got = st["per_shape"]["box_0001"]["metrics"]["32|octnetfusion"]
    s = DS.load_sample(path)
    ref = RB.evaluate_sample(s, 32, 4, 0.02, None, ("octnetfusion",), model=net)["octnetfusion"]
    shipped = RB.evaluate_sample(s, 32, 4, 0.02, None, ("octnetfusion",))["octnetfusion"]
    np.testing.assert_allclose(got, ref, rtol=1e-12)
    assert abs(got[0] - shipped[0]) > 1e-3                       # not the shipped octnetfusion-32
    assert st["summary"]["32"]["octnetfusion"]["seen"] == [*got, 1]
    kw = dict(classes=("bed",), n_test=1, root=root, unseen=unseen, log=lambda *_: None, resolutions=[32])
    monkeypatch.setattr(RB, "evaluate_sample", lambda *a, **k: pytest.fail("resumed run recomputed a shape"))
    assert RB.run_categories(bl_path, out, weights=w, **kw)["per_shape"] == st["per_shape"]
    for other in (w2, None):
        with pytest.raises(ValueError, match="other weights"):
            RB.run_categories(bl_path, out, weights=other, **kw)
    with pytest.raises(ValueError, match="resolutions: the baselines have"):
        RB.run_categories(bl_path, out, weights=w, **{**kw, "resolutions": [128]})
