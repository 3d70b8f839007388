"""The shipped SR networks on data outside the benchmark (thesis §3.4.5; issue 10's generality).

No training here: the shipped weights are loaded (sha256-checked) and applied to Middlebury
maps that are in neither Table 3.6 nor Table 3.7 — the *right* views of Moebius (half size,
695x555) and Cones (quarter size) — as 8-bit arrays (``uint8``, the files' stored values), in
disparity pixels of another scale (mapped by ``value_range="auto"``), at odd input sizes, with
noise-free bicubic, noise-free nearest and noisy (benchmark) inputs.  Each estimate must have
the right shape, be finite, and beat the interpolation baseline by the stated margin.
"""
from __future__ import annotations

import numpy as np
import pytest
import torch

from thesislib import data
from thesislib.depth.baselines import upsample
from thesislib.depth.degradation import degrade, downsample
from thesislib.depth.inference import PRETRAINED, pretrained, super_resolve
from thesislib.depth.metrics import evaluate

torch.set_num_threads(1)

#: odd low-resolution sizes (h, w) and the offset of the high-resolution crop, per factor
_LR = {2: ((271, 345), (5, 3)), 4: ((137, 171), (3, 7)), 8: ((69, 85), (1, 5)),
       16: ((33, 43), (3, 5))}


def _net(name):
    try:
        return pretrained(name)
    except Exception as exc:  # not shipped in this checkout
        pytest.skip(f"{name} not available: {exc}")


def _fill(t, v):
    """Unknown pixels (the file's 0) set to the median of the known ones, for the degradation."""
    return np.where(v, t, np.median(t[v]))


def _moebius_right_8bit(f):
    s = data.load_middlebury2005("moebius", size="half", view="right")
    raw = np.rint(s.disparity * s.scale).astype(np.uint8)  # the stored 8-bit values
    (h, w), (r, c) = _LR[f]
    t = raw[r:r + f * h, c:c + f * w]
    return t, s.valid[r:r + f * h, c:c + f * w]


@pytest.fixture(scope="module", params=[n for n in ("net-x2", "net-x4", "net-x2-nf", "net-x4-nf", "net-x4-ft", "pdnet-x4-ft",
                                                  "pdnet-x4-ft-k30", "net-x4-ft2", "net-x4-ft3", "pdnet-x4-ft3",
                                                  "net-x8", "net-x16", "pdnet-x8", "pdnet-x16",
                                                  "pdnet-x4-ft4")
                                        if n in PRETRAINED])
def shipped(request):
    name = request.param
    net = _net(name)
    f = net.factor
    t8, v = _moebius_right_8bit(f)
    t = t8.astype(np.float64)
    tf = _fill(t, v)
    cases = {
        "bicubic, noise-free": np.clip(np.rint(downsample(tf, f, "bicubic")), 0, 255).astype(np.uint8),
        "nearest, noise-free": downsample(t, f, "nearest").astype(np.uint8),
        "bicubic, noisy": np.clip(degrade(tf, f, "benchmark", rng=5, quantize=True), 0, 255
                                  ).astype(np.uint8),
    }
    out = {}
    for kind, lr in cases.items():
        est = super_resolve(net, lr, f)
        out[kind] = (lr, est, {m: evaluate(upsample(lr.astype(np.float64), f, m), t, v)["MAE"]
                               for m in ("bicubic", "bilinear", "nearest")},
                     evaluate(est, t, v)["MAE"])
    return name, net, f, t, v, out


def test_odd_sizes_and_8bit_input_give_finite_maps_of_the_right_shape(shipped):
    name, net, f, t, v, out = shipped
    for kind, (lr, est, _, _) in out.items():
        assert lr.dtype == np.uint8 and lr.shape == _LR[f][0] and all(n % 2 for n in lr.shape)
        assert est.shape == t.shape == (f * lr.shape[0], f * lr.shape[1]), kind
        assert est.dtype == np.float64 and np.isfinite(est).all(), kind
        # same values as a float map: the dtype of the input does not matter
        np.testing.assert_allclose(super_resolve(net, lr.astype(np.float32), f), est, atol=1e-4)


def test_beats_interpolation_on_an_unseen_scene(shipped):
    """net-x2/net-x4 (noisy training, Table 3.7) on bicubic inputs with and without noise;
    net-x2-nf/net-x4-nf (noise-free nearest training, Table 3.6) on nearest inputs."""
    name, net, f, t, v, out = shipped
    if name.endswith("-nf"):
        _, _, base, mae = out["nearest, noise-free"]
        assert mae < 0.9 * base["bicubic"] and mae < base["nearest"], (name, mae, base)
        return
    # noise-free bicubic input: net-x4 clearly better than bicubic; net-x2 (60 % noisy training,
    # Huber loss) only just (0.449 vs 0.451 px on this map): it is the Table 3.7 network
    _, _, base, mae = out["bicubic, noise-free"]
    assert mae < {"net-x2": 1.0}.get(name, 0.95) * base["bicubic"], (name, mae, base)
    # noisy: at most half of bilinear's error at x2/x4; the margin widens with the factor as in
    # the thesis's Table 3.7 (Net / Bilinear MAE 0.26 at x4, 0.36 at x8, 0.52 at x16)
    _, _, base, mae = out["bicubic, noisy"]
    assert mae < {8: 0.7, 16: 0.85}.get(f, 0.5) * base["bilinear"], (name, mae, base)


def test_other_units_are_mapped_and_beat_bicubic(shipped):
    """Cones, right view, in quarter-size disparity pixels (18-52 px, outside the trained range)."""
    name, net, f, _, _, _ = shipped
    s = data.load_middlebury2003("cones", view="right")
    disp = s.disparity
    if min(disp.shape) // f < 28:  # x16: a Cones input would be smaller than the receptive field;
        s = data.load_middlebury2005("moebius", size="half", view="right")  # Moebius right, in
        disp = s.disparity / 2.0  # quarter-size disparity pixels as well (10-55 px)
    (h, w), (r, c) = _LR[f]
    h, w = min(h, (disp.shape[0] - r) // f), min(w, (disp.shape[1] - c) // f)
    h, w = h - (1 - h % 2), w - (1 - w % 2)  # odd
    t = disp[r:r + f * h, c:c + f * w].astype(np.float64)
    v = s.valid[r:r + f * h, c:c + f * w]
    kind = "nearest" if name.endswith("-nf") else "bicubic"
    lr = downsample(_fill(t, v), f, kind)
    est = super_resolve(net, lr, f)
    assert est.shape == t.shape
    # the estimate is in the input's units: scaling the input scales the estimate
    np.testing.assert_allclose(super_resolve(net, 0.5 * lr, f), 0.5 * est, rtol=1e-5, atol=1e-4)
    assert evaluate(est, t, v)["MAE"] < evaluate(upsample(lr, f, "bicubic"), t, v)["MAE"], (name, kind)
