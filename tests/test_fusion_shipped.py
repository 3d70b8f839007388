"""The shipped OctNetFusion networks (issue 13): registry, default choice per resolution, and the
trained 32³ → 64³ network against VolFus on shapes it never saw (not ModelNet furniture)."""
from __future__ import annotations

import pytest
import torch

from thesislib import data
from thesislib.fusion import octnetfusion as onf


def test_default_name_is_the_network_trained_at_the_largest_level_not_above_r():
    assert onf.default_name(64) == onf.default_name(128) == onf.default_name(256) == "octnetfusion-64"
    assert onf.default_name(32) == onf.default_name(48) == "octnetfusion-32"
    assert onf.default_name(16) == "octnetfusion-32"             # below every trained level: the smallest
    assert set(onf.DEFAULTS) <= set(onf.PRETRAINED) and len({onf.TRAINED_AT[n] for n in onf.DEFAULTS}) == len(onf.DEFAULTS)


@pytest.mark.parametrize("name", sorted(onf.PRETRAINED))
def test_every_shipped_network_verifies_loads_and_has_a_card(name):
    data.verify(onf.PRETRAINED[name])                               # sha256 of the manifest
    m = onf.pretrained(name)
    assert not m.training and m.resolutions[-1] == onf.TRAINED_AT[name] == int(name.split("-")[1])
    assert m.train_config["levels"] == list(m.resolutions) and m.train_config["encoding"] == "tsdf"
    assert data.path(f"fusion/{name}.md").is_file()
    with pytest.raises(ValueError, match="unknown pretrained"):
        onf.pretrained("octnetfusion-7")


def test_fuse_at_64_uses_the_64_network_and_it_beats_volfus_on_a_box_it_never_saw():
    """A 1.0 x 0.6 x 0.3 box in a non-canonical pose (trained on chairs and desks): the default network at
    64³ is octnetfusion-64, and its MAE is below VolFus's on the same four noisy views."""
    import numpy as np
    import trimesh

    from thesislib.fusion import evaluate as EV

    onf._CACHE.clear()
    box = trimesh.creation.box((1.0, 0.6, 0.3))
    c, s = np.cos(0.4), np.sin(0.4)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    box.apply_transform(np.block([[rot, np.zeros((3, 1))], [np.zeros((1, 3)), np.ones((1, 1))]]))
    torch.manual_seed(0)
    onf_m = EV.evaluate_mesh(box, "octnetfusion", resolution=64, n_views=4, sigma=0.02, seed=3)
    assert set(onf._CACHE) == {"octnetfusion-64"}
    vf = EV.evaluate_mesh(box, "volfus", resolution=64, n_views=4, sigma=0.02, seed=3)
    assert onf_m["mae"] < vf["mae"], (onf_m, vf)
    assert 0.5 < onf_m["iou"] <= 1.0


def test_fine_tuned_64_network_beats_volfus_on_a_shape_it_never_saw():
    """octnetfusion-64-v2 (not a default) through fuse(model=...) on a rotated 1.2 x 0.5 x 0.4 box:
    a lower MAE than VolFus on the same four noisy views, against the 80-view ground truth."""
    import numpy as np
    import trimesh

    from thesislib.fusion import dataset, evaluate, grid, metrics, volfus

    box = trimesh.creation.box((1.2, 0.5, 0.4))
    c, s = np.cos(0.7), np.sin(0.7)
    box.apply_transform(np.array([[1.0, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1]]))
    depths, cams, _ = dataset.sample_inputs(box, "box_v2", n_views=4, sigma=0.02, seed=5)
    gt = evaluate.ground_truth(grid.normalize_mesh(box), [64])[64]
    f = onf.fuse(depths, cams, 64, model=onf.pretrained("octnetfusion-64-v2"))
    vf = volfus.volfus(depths, cams, 64)
    assert metrics.mae_mm(f, gt) < metrics.mae_mm(vf, gt)
    assert float(f.abs().max()) <= grid.truncation(64) + 1e-9
