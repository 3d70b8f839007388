"""thesislib.depth.experiments: the Tables 3.1/3.2 driver (thesis §3.4.1-3.4.2).

The driver's bookkeeping on a tiny config: every row trained on the same budget, the results
file rewritten after every row, a restart skips finished rows and gives the same file, and
Table 3.2's MSE row (the same config as Table 3.1's MSRCNN(5,d,r) row) is copied, not
retrained. The noisy Middlebury test set is replaced by a small synthetic one so that the
test takes seconds; the real run evaluates on Art, Books and Moebius.
"""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from thesislib.depth import experiments as ex
from thesislib.depth.degradation import degrade
from thesislib.depth.metrics import evaluate, mean_metrics

torch.set_num_threads(1)


def _write_maps(root, split, n, seed, shape=(96, 96)):
    rng = np.random.default_rng(seed)
    (root / split).mkdir(parents=True, exist_ok=True)
    yy, xx = np.mgrid[:shape[0], :shape[1]]
    for i in range(n):
        d = 100.0 + 0.3 * xx + 0.2 * yy
        cy, cx, r = rng.integers(0, shape[0]), rng.integers(0, shape[1]), rng.integers(5, 12)
        d[(yy - cy) ** 2 + (xx - cx) ** 2 < r * r] = rng.uniform(120, 200)
        np.savez(root / split / f"{i:05d}.npz", disparity=d.astype(np.float32),
                 valid=np.ones(shape, bool))


@pytest.fixture
def tiny(tmp_path, monkeypatch):
    _write_maps(tmp_path, "train", 2, 0)
    _write_maps(tmp_path, "val", 1, 1)
    t = np.load(tmp_path / "val" / "00000.npz")["disparity"].astype(np.float64)
    lr = degrade(t, 4, "benchmark", rng=0, quantize=True)

    def fake_noisy(estimate, factors=(4,)):
        return {f: {"mean": mean_metrics([evaluate(estimate(lr, f), t)])} for f in factors}

    monkeypatch.setattr(ex, "evaluate_noisy", fake_noisy)
    monkeypatch.setattr(ex, "TABLE_3_1_ROWS", [
        ("ESPCNN(4)", "ESPCNN", {"n": 4}),
        ("MSRCNN(5,d,r)", "MSRCNN", {"n": 5, "up": "d", "residual": True})])
    monkeypatch.setattr(ex, "TABLE_3_2_ROWS", [("MSE", {"name": "mse"}),
                                               ("Huber eps=0.004", {"name": "huber", "eps": 0.004})])
    cfg = {"factor": 4, "train": {"dir": str(tmp_path), "split": "train"},
           "val": {"dir": str(tmp_path), "split": "val"}, "epochs": 2, "batch_size": 2,
           "patch_size": 32, "patches_per_map": 2, "val_size": 32, "max_steps_per_epoch": 1,
           "seed": 0, "width": 4, "local_mean": 3,
           "scaling": {"offset": 145.0, "scale": 25.0, "train_range": [70.0, 220.0]},
           "runs_dir": str(tmp_path / "runs")}
    return cfg, tmp_path


def test_every_row_same_budget_and_duplicate_row_copied(tiny):
    cfg, tmp = tiny
    out = tmp / "tables.json"
    res = ex.run_tables(cfg, out)
    assert sorted(res["3.1"]) == ["ESPCNN(4)", "MSRCNN(5,d,r)"]
    assert sorted(res["3.2"]) == ["Huber eps=0.004", "MSE"]
    assert res["budget"]["epochs"] == 2 and res["budget"]["max_steps_per_epoch"] == 1
    assert res["budget"]["width"] == 4 and res["budget"]["val_size"] == 32
    assert res["scale"].startswith("REDUCED") and "2 epochs x 1 steps of 2 patches of 32^2" in res["scale"]
    # Table 3.2's MSE row is Table 3.1's MSRCNN(5,d,r) row: copied, not trained again
    mse, ref = res["3.2"]["MSE"], res["3.1"]["MSRCNN(5,d,r)"]
    assert mse["same_as"] == "Table 3.1 MSRCNN(5,d,r)"
    assert {k: v for k, v in mse.items() if k != "same_as"} == ref
    assert not (tmp / "runs" / "3_2_MSE").exists()
    # every trained row ran the same number of steps and epochs
    for table, label in (("3.1", "ESPCNN(4)"), ("3.1", "MSRCNN(5,d,r)"),
                         ("3.2", "Huber eps=0.004")):
        slug = "".join(c if c.isalnum() else "_" for c in f"{table}_{label}")
        hist = json.loads((tmp / "runs" / slug / "history.json").read_text())["history"]
        assert [h["steps"] for h in hist] == [1, 1]
    # the Huber row's eps is the thesis's 0.004 on d/255, converted to the (d-145)/25 units
    w = torch.load(tmp / "runs" / "3_2_Huber_eps_0_004" / "best.pt", weights_only=False)
    assert w["config"]["loss"]["eps"] == pytest.approx(0.004 * 255 / 25)
    assert json.loads(out.read_text()) == json.loads(json.dumps(res))


def test_restart_skips_finished_rows_and_gives_the_same_file(tiny, monkeypatch):
    cfg, tmp = tiny
    full = ex.run_tables(cfg, tmp / "full.json")
    calls = []
    from thesislib.depth import train as train_mod  # run_tables imports train from it
    orig = train_mod.train

    def killed_after_first(c, **kw):
        calls.append(c["out_dir"])
        if len(calls) > 1:
            raise KeyboardInterrupt("killed")
        return orig(c, **kw)

    cfg2 = dict(cfg, runs_dir=str(tmp / "runs2"))
    monkeypatch.setattr(train_mod, "train", killed_after_first)
    with pytest.raises(KeyboardInterrupt):
        ex.run_tables(cfg2, tmp / "part.json")
    part = json.loads((tmp / "part.json").read_text())
    assert list(part["3.1"]) == ["ESPCNN(4)"] and part["3.2"] == {}
    calls.clear()

    def counted(c, **kw):
        calls.append(c["out_dir"])
        return orig(c, **kw)

    monkeypatch.setattr(train_mod, "train", counted)
    res = ex.run_tables(cfg2, tmp / "part.json")
    # the finished row is skipped; the MSE row of 3.2 is copied; two rows train
    assert [c.rsplit("/", 1)[-1] for c in calls] == ["3_1_MSRCNN_5_d_r_", "3_2_Huber_eps_0_004"]
    strip = lambda r: {t: {k: {m: v for m, v in row.items() if m != "seconds"}  # noqa: E731
                           for k, row in r[t].items()} for t in ("3.1", "3.2")}
    assert strip(res) == strip(full)


def test_card_counts_the_maps_a_config_names(tmp_path):
    """The card's map counts: explicit lists by length, folder entries by their count, and
    resolve_files picks exactly that many files."""
    from thesislib.depth.train import resolve_files
    _write_maps(tmp_path, "train", 3, seed=0)
    spec = {"dir": str(tmp_path), "split": "train", "count": 2}
    assert ex._map_count(spec) == "2 (train/, the first 2)" and len(resolve_files(spec)) == 2
    assert ex._map_count({"dir": str(tmp_path), "split": "train"}) == "all of train/"
    assert ex._map_count(resolve_files({"dir": str(tmp_path), "split": "train"})) == "3"
