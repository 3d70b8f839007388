"""Dataset builder (thesislib.fusion.dataset): an interrupted build resumed ends with the bytes of an
uninterrupted one, temporary files are ignored, settings are not mixed, a file holds what it says.

The shapes are primitives standing in for ModelNet (``modelnet.shapes``/``load_shape`` patched) and
the cameras are small (6 ground-truth views at 80 x 60, input views at 160 x 120) so that a sample
renders in about a second; everything else is the real pipeline (Mitsuba renders, VolFus, encodings,
grid-octrees, atomic writes)."""
from __future__ import annotations

import functools

import numpy as np
import pytest
import torch
import trimesh

from thesislib.fusion import dataset as D
from thesislib.fusion import encodings as E
from thesislib.fusion import evaluate as EV
from thesislib.fusion import grid as G
from thesislib.fusion import views as V
from thesislib.octree import fast, modelnet

RES = (16,)
SMALL = dict(fx=V.FOCAL / 4, fy=V.FOCAL / 4, cx=79.5, cy=59.5, width=160, height=120)


def _meshes() -> dict[str, trimesh.Trimesh]:
    cyl = trimesh.creation.cylinder(radius=0.3, height=1.5, sections=24)
    return {"chair_0001": trimesh.creation.box(extents=(1.0, 0.6, 0.4)),
            "chair_0002": trimesh.creation.icosphere(subdivisions=2, radius=2.0),
            "chair_0003": cyl}


@pytest.fixture
def small_pipeline(monkeypatch):
    """Fake ModelNet listing and small cameras (the builder's code path is unchanged)."""
    meshes = _meshes()
    fake = {split: [modelnet.Shape(n, "chair", 2, f"{n}.off", f"sha-{n}", 0, False) for n in names]
            for split, names in (("train", ["chair_0001", "chair_0002"]), ("test", ["chair_0003"]))}
    monkeypatch.setattr(modelnet, "shapes", lambda split, classes=None, **kw: list(fake[split]))
    monkeypatch.setattr(modelnet, "load_shape", lambda sh: meshes[sh.name].copy())
    monkeypatch.setattr(EV, "ground_truth", functools.partial(EV.ground_truth, n_views=6, scale=0.125))

    def input_cameras(n_views, seed):
        idx = V.input_view_indices(n_views, seed)
        cams = V.sphere_cameras(V.N_GT_VIEWS, **SMALL)
        return idx, [cams[k] for k in idx]

    monkeypatch.setattr(EV, "input_cameras", input_cameras)
    return meshes


def _build(root, **kw):
    args = dict(classes=["chair"], n_train=2, n_test=1, resolutions=RES, n_views=4, sigma=0.02, seed=3,
                root=root, progress=False)
    args.update(kw)
    return D.build(**args)


def _files(root) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_interrupted_build_resumes_to_the_files_of_an_uninterrupted_one(small_pipeline, tmp_path):
    ref_root, root = tmp_path / "ref", tmp_path / "run"
    assert _build(ref_root) == 3
    ref = _files(ref_root)
    assert len(ref) == 3 and all(k.endswith(".pt") for k in ref)

    # run 1 is stopped after k = 2 written shapes (a Ctrl-C between two shapes) ...
    seen = []

    def stop_after_two(line):
        seen.append(line)
        if len(seen) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        _build(root, log=stop_after_two)
    first = sorted(p for p in root.rglob("*.pt"))
    assert len(first) == 2
    stamps = {p: (p.stat().st_ino, p.stat().st_mtime_ns) for p in first}
    # ... and a killed writer left its temporary files behind (old and current naming)
    cls_dir = first[0].parent
    (cls_dir / ".tmp-k1ll3d.pt").write_bytes(b"half a zip")
    (cls_dir / ".chair_0003.pt.k1ll3d.tmp").write_bytes(b"half a zip")
    assert len(D.list_samples(root, "train")) == 2            # the half-written file is not a sample

    assert _build(root) == 1                                   # only the missing shape is built
    assert {p: (p.stat().st_ino, p.stat().st_mtime_ns) for p in first} == stamps   # not rewritten
    got = {k: v for k, v in _files(root).items() if not k.rsplit("/", 1)[-1].startswith(".")}
    assert got.keys() == ref.keys()
    for k in ref:
        assert got[k] == ref[k], f"{k} differs from the uninterrupted build"
    assert _build(root) == 0
    assert [p.name for p in D.list_samples(root, "train")] == ["chair_0001.pt", "chair_0002.pt"]
    assert [p.name for p in D.list_samples(root, "test")] == ["chair_0003.pt"]


def test_resume_with_other_settings_is_refused(small_pipeline, tmp_path):
    root = tmp_path / "run"
    assert _build(root, n_train=1, n_test=0) == 1
    with pytest.raises(ValueError, match=r"sigma=0\.02 \(now 0\.03\)"):
        _build(root, sigma=0.03)
    with pytest.raises(ValueError, match=r"seed=3 \(now 4\)"):
        _build(root, seed=4)
    with pytest.raises(ValueError, match="resolutions"):
        _build(root, resolutions=(16, 32))
    (D.list_samples(root, "train")[0]).write_bytes(b"not a torch file")
    with pytest.raises(ValueError, match="cannot be read"):
        _build(root)


def test_a_sample_holds_the_ground_truth_and_the_encodings_of_its_seeded_noisy_views(small_pipeline, tmp_path):
    root = tmp_path / "run"
    _build(root, n_train=1, n_test=0)
    s = D.load_sample(D.list_samples(root, "train")[0])
    m = s["meta"]
    assert m["name"] == "chair_0001" and m["sample_seed"] == D.sample_seed(3, "chair_0001")
    assert m["resolutions"] == [16] and len(m["views"]) == D.MAX_VIEWS
    assert set(m["input_views"]) == set(V.input_view_indices(4, m["sample_seed"]).tolist()) <= set(m["views"])
    world = G.normalize_mesh(small_pipeline["chair_0001"])
    gt = EV.ground_truth(world, 16)[16]
    assert torch.equal(fast.to_dense(s["target"][16])[0, 0], gt.to(torch.float32))
    # the inputs are recomputed from the stored noise-free renders and the sample's seed (Eq. 4.21) ...
    sub = np.isin(m["views"], m["input_views"])
    all_cams = V.sphere_cameras(V.N_GT_VIEWS, **SMALL)
    cams = [all_cams[k] for k, keep in zip(m["views"], sub) if keep]
    noisy = EV.noisy_inputs(s["depths"].numpy()[sub], m["sigma"], m["sample_seed"])
    # ... and sample_inputs renders exactly these views and noise from the mesh
    again, cams2, views2 = D.sample_inputs(small_pipeline["chair_0001"], "chair_0001", 4, 0.02, seed=3)
    assert views2 == m["input_views"] and np.array_equal(again, noisy)
    assert all(np.array_equal(a.rotation, b.rotation) for a, b in zip(cams, cams2))
    for enc in E.ENCODINGS:
        x = E.encode(noisy, cams, 16, enc)
        assert torch.allclose(fast.to_dense(s["inputs"][16][enc])[0], x.to(torch.float32), atol=1e-6), enc
    t = fast.to_dense(s["target"][16])[0, 0]
    tau = G.truncation(16)
    assert float(t.abs().max()) <= tau + 1e-6 and (t < 0).any() and (t > 0).any()


def test_builder_bad_input(tmp_path):
    with pytest.raises(ValueError, match="n_train"):
        D.build(["chair"], -1, 0, root=tmp_path, progress=False)
    with pytest.raises(ValueError, match="classes"):
        D.build(["airplane"], 1, 0, root=tmp_path, progress=False)
    with pytest.raises(ValueError, match="seed"):
        D.sample_seed(-1, "chair_0001")
    with pytest.raises(ValueError, match="n_views"):
        D.build_sample(trimesh.creation.box(), name="x", n_views=7)
    with pytest.raises(ValueError, match="n_views"):
        D.sample_inputs(trimesh.creation.box(), "x", n_views=0)
    with pytest.raises(ValueError, match="no dataset files"):
        D.FusionSamples("train", 16, root=tmp_path)
    with pytest.raises(ValueError, match="encoding"):
        D.FusionSamples("train", 16, encoding="sdf", root=tmp_path)
    assert np.isfinite(D.sample_seed(0, "a"))


def test_training_inputs_are_the_pools_of_the_finest_encoding_as_at_test_time(small_pipeline, tmp_path):
    """dataset_samples feeds every coarser level the 2³ average pool of the finest level's normalised
    encoding -- what ``octnetfusion.fuse`` feeds at test time -- not the coarser encoding the sample
    also stores (which is in units of its own truncation and differs)."""
    from thesislib.fusion import train as T

    root = tmp_path / "run"
    _build(root, n_train=1, n_test=0, resolutions=(8, 16))
    s = D.load_sample(D.list_samples(root, "train")[0])
    (sample,) = T.dataset_samples("train", [8, 16], "tsdf", root=root)
    x16 = T.normalize_encoding(fast.to_dense(s["inputs"][16]["tsdf"])[0], "tsdf", G.truncation(16))
    assert torch.equal(sample["inputs"][1], x16)
    assert torch.equal(sample["inputs"][0], torch.nn.functional.avg_pool3d(x16[None], 2)[0])
    stored8 = T.normalize_encoding(fast.to_dense(s["inputs"][8]["tsdf"])[0], "tsdf", G.truncation(8))
    assert not torch.allclose(sample["inputs"][0], stored8, atol=1e-3)   # the stored one is different
    # the finest target is the stored ground truth in metres; a level without stored inputs is refused
    assert torch.equal(sample["tsdf_m"], fast.to_dense(s["target"][16])[0, 0].double())
    with pytest.raises(ValueError, match="finest level 64"):
        T.dataset_samples("train", [32, 64], "tsdf", root=root)
