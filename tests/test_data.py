"""Tests of thesislib.data: registry against MANIFEST.md and disk, checksum errors, loaders."""
from __future__ import annotations

import os
import re
import shutil

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from hypothesis.extra.numpy import arrays

from thesislib import data as D

IMAGE_SUFFIXES = (".png", ".pgm")


def _manifest_stats(entry: D.Entry) -> dict:
    """Shape, range, zero fraction and unique values written in the manifest's last column."""
    v = entry.verification
    out = {"shape": tuple(int(x) for x in re.search(r"shape=\(([\d, ]+)\)", v).group(1).split(","))}
    lo, hi = re.search(r"range=\[(\d+),(\d+)\]", v).groups()
    out["range"] = (int(lo), int(hi))
    out["zero"] = float(re.search(r"zero-fraction=([\d.]+)", v).group(1))
    uniq = re.search(r"unique=\[([\d, ]+)\]", v)
    out["unique"] = [int(x) for x in uniq.group(1).split(",")] if uniq else None
    return out


IMAGES = [n for n in D.files() if n.endswith(IMAGE_SUFFIXES)]


# ---------------------------------------------------------------------------- registry
def test_registry_matches_manifest_rows_and_disk():
    text = (D.DATA_DIR / D.MANIFEST_NAME).read_text()
    rows = [ln for ln in text.splitlines() if re.match(r"^\| [^|]+ \| [^|]+ \|", ln)
            and re.search(r"\| [0-9a-f]{64} \|", ln) and not ln.startswith("| staged file")]
    assert len(D.files()) == len(rows) >= 77  # 76 benchmark files + generated results
    assert D.unregistered() == []  # no data file on disk without a manifest row
    on_disk = {p.relative_to(D.DATA_DIR).as_posix() for p in D.DATA_DIR.rglob("*") if p.is_file()}
    assert on_disk - {D.MANIFEST_NAME} == set(D.files())


def test_every_registered_file_verifies_and_sizes_match():
    paths = D.verify_all()
    for name, p in zip(D.files(), paths):
        assert p == D.DATA_DIR / name
        assert p.stat().st_size == D.registry()[name].size
        assert D.sha256_file(p) == D.registry()[name].sha256


def test_files_by_dataset_partition_the_registry():
    sets = sorted({e.dataset for e in D.registry().values()})
    assert {"meshes", "middlebury2001", "middlebury2003_quarter",
            "middlebury2005_full_park_ferstl", "middlebury2005_half", "middlebury2005_third",
            "modelnet", "modelnet10", "results"} <= set(sets)  # plus generated sets (weights)
    assert sum(len(D.files(s)) for s in sets) == len(D.files())
    with pytest.raises(ValueError, match="dataset must be one of"):
        D.files("middlebury2014")


@pytest.mark.parametrize("name", IMAGES)
def test_image_values_as_in_manifest(name):
    """np.asarray(PIL image) gives the shape, range, zero fraction (and palette indices) listed."""
    img = D.read_image(name)
    stats = _manifest_stats(D.registry()[name])
    assert img.dtype == np.uint8
    assert img.shape == stats["shape"]
    assert (int(img.min()), int(img.max())) == stats["range"]
    assert abs(float(np.mean(img == 0)) - stats["zero"]) <= 5e-5
    if stats["unique"] is not None:
        assert np.unique(img).tolist() == stats["unique"]


# ------------------------------------------------------------------------------ errors
def _copy_to(tmp_path, name):
    dst = tmp_path / name
    dst.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(D.DATA_DIR / name, dst)
    return dst


def test_corrupt_file_names_file_expected_checksum_and_source(tmp_path, monkeypatch):
    name = "middlebury2001/tsukuba/disp3.pgm"
    dst = _copy_to(tmp_path, name)
    monkeypatch.setenv("THESISLIB_DATA", str(tmp_path))
    assert D.path(name) == dst  # intact copy verifies
    raw = bytearray(dst.read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    dst.write_bytes(bytes(raw))
    os.utime(dst, ns=(1, 1))  # a changed file is hashed again, not served from the cache
    with pytest.raises(D.CorruptDataError) as err:
        D.path(name)
    msg = str(err.value)
    entry = D.registry()[name]
    assert isinstance(err.value, ValueError)
    assert name in msg and entry.sha256 in msg and D.sha256_file(dst) in msg
    assert "fjordyo0707/StereoMatching-CostFilter" in msg and entry.commit in msg


def test_verification_is_cached_per_process(monkeypatch):
    name = "middlebury2003_quarter/Cones/occl.png"
    D.verify(name)

    def no_hashing(*args, **kwargs):
        raise AssertionError("hashed again")

    monkeypatch.setattr(D, "sha256_file", no_hashing)
    assert D.path(name) == D.DATA_DIR / name  # served from the cache, not hashed again


def test_loaders_follow_root_and_environment(tmp_path, monkeypatch):
    for f in ("disp3.pgm", "im3.png", "im4.png"):
        _copy_to(tmp_path, f"middlebury2001/tsukuba/{f}")
    ref = D.load_middlebury2001("tsukuba")
    got = D.load_middlebury2001("tsukuba", root=tmp_path)
    np.testing.assert_array_equal(got.disparity, ref.disparity)
    monkeypatch.setenv("THESISLIB_DATA", str(tmp_path))
    assert D.data_dir() == tmp_path
    np.testing.assert_array_equal(D.load_middlebury2001("tsukuba").valid, ref.valid)
    with pytest.raises(D.MissingDataError, match="venus/disp2.pgm"):
        D.load_middlebury2001("venus")


def test_truncated_file_reports_size(tmp_path):
    name = "middlebury2005_third/Art/dmin.txt"
    dst = _copy_to(tmp_path, name)
    dst.write_bytes(b"20")
    with pytest.raises(D.CorruptDataError, match=r"found 2 bytes instead of 3"):
        D.verify(name, root=tmp_path)


def test_missing_file_error(tmp_path):
    name = "meshes/stanford-bunny.obj"
    with pytest.raises(D.MissingDataError) as err:
        D.path(name, root=tmp_path)
    assert isinstance(err.value, FileNotFoundError)
    msg = str(err.value)
    assert name in msg and D.registry()[name].sha256 in msg
    assert "alecjacobson/common-3d-test-models" in msg


def test_unknown_name_lists_close_matches():
    with pytest.raises(D.UnknownDataError) as err:
        D.path("middlebury2001/tsukuba/disp4.pgm")
    assert isinstance(err.value, KeyError)
    assert "middlebury2001/tsukuba/disp3.pgm" in str(err.value)
    with pytest.raises(TypeError, match="name must be a str"):
        D.path(3)
    with pytest.raises(D.UnknownDataError, match="stanford-bunny"):
        D.load_mesh_path("stanford-bunnie")


def test_bad_arguments_name_argument_and_value():
    with pytest.raises(ValueError, match=r"scene must be one of .*got 'kitti'"):
        D.load_middlebury2001("kitti")
    with pytest.raises(ValueError, match=r"view must be 'left' or 'right', got 'center'"):
        D.load_middlebury2003("cones", view="center")
    with pytest.raises(ValueError, match=r"size must be 'third' or 'half'"):
        D.load_middlebury2005("art", size="full")
    with pytest.raises(ValueError, match=r"scene must be one of \['moebius'\], got 'art'"):
        D.load_middlebury2005("art", size="half")
    with pytest.raises(TypeError, match="raw must be an integer array"):
        D.decode_disparity(np.zeros((2, 2)), D.encoding("middlebury2001", "venus"))


# ---------------------------------------------------------------------------- decoding
@settings(deadline=None, max_examples=40)
@given(raw=arrays(np.uint8, st.tuples(st.integers(1, 6), st.integers(1, 6))),
       scale=st.sampled_from([1, 2, 3, 4, 8, 16]), unknown=st.sampled_from([None, 0]))
def test_decode_disparity_inverts_encoding(raw, scale, unknown):
    enc = D.DisparityEncoding(scale, unknown, "test")
    disp, valid = D.decode_disparity(raw, enc)
    assert disp.dtype == np.float32 and valid.dtype == bool
    np.testing.assert_array_equal(valid, np.ones_like(valid) if unknown is None else raw != 0)
    np.testing.assert_array_equal(np.rint(disp[valid] * scale).astype(np.uint8), raw[valid])
    assert np.all(disp[~valid] == 0)


def _check_decoded(sample, disp_name):
    raw = D.read_image(disp_name)
    stats = _manifest_stats(D.registry()[disp_name])
    assert sample.disparity.dtype == np.float32 and sample.valid.dtype == bool
    assert sample.disparity.shape == stats["shape"]
    assert sample.left.shape[:2] == sample.right.shape[:2] == stats["shape"]
    s = sample.scale
    vals = sample.disparity[sample.valid]
    lo = stats["range"][0] if sample.encoding.unknown is None else raw[raw > 0].min()
    assert np.isclose(vals.min(), lo / s) and np.isclose(vals.max(), stats["range"][1] / s)
    expected_invalid = stats["zero"] if sample.encoding.unknown == 0 else 0.0
    assert abs(float(1 - sample.valid.mean()) - expected_invalid) <= 5e-5


def test_tsukuba_scale_and_border():
    s = D.load_middlebury2001("tsukuba")
    _check_decoded(s, "middlebury2001/tsukuba/disp3.pgm")
    assert s.shape == (288, 384) and s.scale == 16
    assert abs(float(1 - s.valid.mean()) - 0.2070) <= 0.001
    assert s.disparity.max() == 224 / 16 == 14.0
    # the unknown pixels are exactly the 18-px border
    border = np.ones(s.shape, bool)
    border[18:-18, 18:-18] = False
    np.testing.assert_array_equal(~s.valid, border)


def test_venus_has_no_unknown_pixels():
    s = D.load_middlebury2001("venus")
    _check_decoded(s, "middlebury2001/venus/disp2.pgm")
    assert s.shape == (383, 434) and s.valid.all()
    assert (s.disparity.min(), s.disparity.max()) == (24 / 8, 158 / 8)


def _lr_consistency(left: D.StereoSample, right: D.StereoSample, mask: np.ndarray,
                    sign: int = 1, factor: float = 1.0) -> float:
    """Fraction of masked left pixels whose match x - d_L in the right view has |d_L - d_R| <= 1.

    ``sign`` and ``factor`` perturb the convention (direction of the shift, scale).
    """
    h, w = left.shape
    yy, xx = np.nonzero(mask & left.valid)
    d = factor * left.disparity[yy, xx]
    xr = np.rint(xx - sign * d).astype(int)
    inside = (xr >= 0) & (xr < w)
    yy, xr, d = yy[inside], xr[inside], d[inside]
    ok = right.valid[yy, xr] & (np.abs(d - factor * right.disparity[yy, xr]) <= 1)
    return float(ok.mean())


def _assert_convention_is_best(left, right, mask, floor):
    """The documented scale and shift direction beat scale x4/3, x3/4 and the reversed shift."""
    best = _lr_consistency(left, right, mask)
    others = [_lr_consistency(left, right, mask, -1), _lr_consistency(left, right, mask, 1, 4 / 3),
              _lr_consistency(left, right, mask, 1, 3 / 4)]
    assert best > floor and best > max(others) + 0.05, (best, others)


@pytest.mark.parametrize("scene", ["cones", "teddy"])
def test_middlebury2003_masks_and_left_right_consistency(scene):
    left = D.load_middlebury2003(scene)
    right = D.load_middlebury2003(scene, view="right")
    Sc = scene.capitalize()
    _check_decoded(left, f"middlebury2003_quarter/{Sc}/disp2.png")
    _check_decoded(right, f"middlebury2003_quarter/{Sc}/disp6.png")
    assert left.shape == (375, 450) and left.scale == 4 and right.masks == {}
    ood = D.read_image(f"middlebury2003_quarter/{Sc}/occ_and_discont.png")
    np.testing.assert_array_equal(left.masks["nonocc"], ood != 0)
    assert not np.any(left.masks["disc"] & ~left.masks["nonocc"])
    assert np.all(left.valid[left.masks["nonocc"]])  # every unknown pixel is occluded
    # scale 4 and the view assignment are right iff left disparities point at matching right ones
    _assert_convention_is_best(left, right, left.masks["nonocc"], 0.97)


@pytest.mark.parametrize("scene", ["art", "books", "moebius"])
def test_middlebury2005_third(scene):
    left = D.load_middlebury2005(scene)
    right = D.load_middlebury2005(scene, view="right")
    Sc = scene.capitalize()
    _check_decoded(left, f"middlebury2005_third/{Sc}/disp1.png")
    _check_decoded(right, f"middlebury2005_third/{Sc}/disp5.png")
    assert left.shape == (370, 463) and left.scale == 3 and left.dmin == 200
    _assert_convention_is_best(left, right, np.ones(left.shape, bool), 0.8)


def test_middlebury2005_half_moebius():
    s = D.load_middlebury2005("moebius", size="half")
    _check_decoded(s, "middlebury2005_half/Moebius/disp1.png")
    assert s.shape == (555, 695) and s.scale == 2 and s.dmin == 200
    r = D.load_middlebury2005("moebius", size="half", view="right")
    _assert_convention_is_best(s, r, np.ones(s.shape, bool), 0.8)


# ------------------------------------------------------------------------- Park/Ferstl
@pytest.fixture(scope="module")
def park():
    return {p.name.split("/")[1]: p for p in D.noisy_middlebury()}


def test_noise_free_benchmark_order_and_scales():
    samples = D.noise_free_middlebury()
    assert [s.name for s in samples] == [
        "middlebury2003_quarter/Teddy", "middlebury2003_quarter/Cones",
        "middlebury2001/tsukuba", "middlebury2001/venus"]
    assert [s.scale for s in samples] == [4, 4, 16, 8]


def test_park_shapes_crop_and_units(park):
    r, c = D.PARK_FERSTL_CROP
    for sc, p in park.items():
        assert p.target.shape == (1088, 1376) and p.target.dtype == np.float32 and p.valid.all()
        np.testing.assert_array_equal(p.view1[r:r + 1088, c:c + 1376], p.color)
        assert {f: a.shape for f, a in p.inputs.items()} == {
            f: (1088 // f, 1376 // f) for f in (2, 4, 8, 16)}
        for f, s in p.inputs.items():  # same units as the target: residual to box average ~ 0
            box = p.target.reshape(1088 // f, f, 1376 // f, f).mean(axis=(1, 3))
            assert abs(float(np.mean(s - box))) < 0.1
            assert 5.0 < float(np.std(s - box)) < 7.0  # the added noise


@pytest.mark.parametrize("size,factor", [("third", 3), ("half", 2)])
def test_park_target_equals_stored_value_of_smaller_sizes(park, size, factor):
    """v_third = 3 d_third = v_half = 2 d_half = full-size disparity (the Park target)."""
    r0, c0 = D.PARK_FERSTL_CROP
    for sc in ("art", "books", "moebius") if size == "third" else ("moebius",):
        small = D.load_middlebury2005(sc, size=size)
        yy, xx = np.nonzero(small.valid)
        fy, fx = factor * yy + (factor == 3) - r0, factor * xx + (factor == 3) - c0
        inside = (fy >= 0) & (fy < 1088) & (fx >= 0) & (fx < 1376)
        full = park[sc].target[fy[inside], fx[inside]]
        diff = full - factor * small.disparity[yy[inside], xx[inside]]
        assert np.median(np.abs(diff)) == 0 and np.mean(np.abs(diff) < 2) > 0.99


def test_park_noise_is_depth_dependent(park):
    """Residual std falls with disparity like c / d (far points are noisier), c about 655."""
    p = park["art"]
    box = p.target.reshape(544, 2, 688, 2).mean(axis=(1, 3))
    res = p.inputs[2] - box
    edges = np.quantile(box, [0, 0.2, 0.4, 0.6, 0.8, 1])
    idx = np.clip(np.digitize(box, edges[1:-1]), 0, 4)
    c = [float(res[idx == i].std() * box[idx == i].mean()) for i in range(5)]
    assert np.ptp(c) / np.mean(c) < 0.1 and 600 < np.mean(c) < 700


def test_park_nearest_neighbour_reproduces_thesis_table_3_7(park):
    """Nearest-neighbour up-sampling RMSE averaged over the 3 scenes = Table 3.7 row."""
    thesis = {2: 6.434, 4: 6.858, 8: 7.546, 16: 8.767}
    for f, expected in thesis.items():
        rmse = [np.sqrt(np.mean((np.kron(p.inputs[f], np.ones((f, f))) - p.target) ** 2))
                for p in park.values()]
        assert round(float(np.mean(rmse)), 3) == expected


# ------------------------------------------------------------------------------ meshes
def test_mesh_paths():
    names = D.mesh_names()
    assert set(names) == {"stanford-bunny", "bed_0001", "chair_0890", "stool_0002",
                          "chair_0001", "chair_0002", "toilet_0001", "toilet_0002"}
    bunny = D.load_mesh_path("stanford-bunny")
    lines = bunny.read_text().splitlines()
    assert sum(ln.startswith("v ") for ln in lines) == 35947
    assert sum(ln.startswith("f ") for ln in lines) == 69451
    chair = D.load_mesh_path("modelnet/normalized_go_mesh/chair_0001.off")
    head = chair.read_text().split()
    assert head[0] == "OFF" and head[1:3] == ["2382", "2234"]


def test_park_bilinear_rounded_reproduces_thesis_table_3_7(park):
    """Bilinear up-sampling (pixel centres aligned, torch) rounded half up, as to 8-bit output."""
    import torch
    thesis = {2: 4.243, 4: 4.832, 8: 5.576, 16: 6.842}
    for f, expected in thesis.items():
        rmse = []
        for p in park.values():
            lr = torch.from_numpy(p.inputs[f].astype(np.float64))[None, None]
            up = torch.nn.functional.interpolate(lr, scale_factor=f, mode="bilinear",
                                                 align_corners=False)[0, 0].numpy()
            rmse.append(np.sqrt(np.mean((np.floor(up + 0.5) - p.target) ** 2)))
        assert round(float(np.mean(rmse)), 3) == expected


# ------------------------------------------------------------------- disparity to depth
@settings(deadline=None, max_examples=30)
@given(d=arrays(np.float64, (3, 4), elements=st.floats(-5, 300)),
       f=st.floats(1, 5000), b=st.floats(0.01, 1), off=st.floats(0, 250))
def test_disparity_to_depth_triangulates(d, f, b, off):
    z = D.disparity_to_depth(d, f, b, off)
    ok = d + off > 0
    fine = d + off > 1e-9          # below, f b / (d + off) may overflow to inf or lose digits (subnormals)
    np.testing.assert_allclose(z[fine] * (d[fine] + off), f * b, rtol=1e-12)
    assert np.all(z[ok] > 0)
    assert np.all(np.isnan(z[~ok]))


def test_disparity_to_depth_mask_and_bad_input():
    d = np.array([[10.0, 20.0]])
    z = D.disparity_to_depth(d, 100.0, 0.5, valid=np.array([[True, False]]))
    assert z[0, 0] == 5.0 and np.isnan(z[0, 1])
    # depth is invariant to the image size: f, d and dmin all scale with the resolution
    assert D.disparity_to_depth(d / 3, 100.0 / 3, 0.5, 200 / 3)[0, 0] == pytest.approx(
        D.disparity_to_depth(d, 100.0, 0.5, 200)[0, 0])
    with pytest.raises(ValueError, match="focal must be > 0, got -1"):
        D.disparity_to_depth(d, -1, 0.5)
    with pytest.raises(ValueError, match="baseline must be > 0, got 0"):
        D.disparity_to_depth(d, 1, 0)
    with pytest.raises(ValueError, match=r"valid must have shape \(1, 2\)"):
        D.disparity_to_depth(d, 1, 1, valid=np.ones(3, bool))
