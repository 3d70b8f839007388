"""The SR network zoo (thesis §3.4.1, Figs. 3.5–3.6): shapes, parameter counts, residuals."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from torch import nn

from thesislib.depth.baselines import upsample

from thesislib.depth.networks import (ESPCNN, FACTORS, MSNET, MSRCNN, RED, SRCNN, VDSRCNN,
                                      grow_factor,
                                      bicubic, build_network, count_parameters,
                                      receptive_field)

torch.set_num_threads(1)


def conv_params(cin, cout, k):
    return cin * cout * k * k + cout


def _nets(f):
    return [SRCNN(f), ESPCNN(3, f, width=8), ESPCNN(3, f, True, width=8), VDSRCNN(4, f, 8),
            RED(4, f, 8), MSNET(f, 8), MSRCNN(2, "p", False, f, 8), MSRCNN(2, "d", True, f, 8)]


@pytest.mark.parametrize("factor", FACTORS)
def test_output_shape_every_factor(factor):
    x = torch.rand(2, 1, 7, 5)
    for net in _nets(factor):
        assert net(x).shape == (2, 1, 7 * factor, 5 * factor), net


def expected_count(net):
    """Parameter counts from the architecture as documented in the docstrings."""
    if isinstance(net, SRCNN):
        return conv_params(1, 64, 9) + conv_params(64, 32, 1) + conv_params(32, 1, 5)
    if isinstance(net, ESPCNN):
        w = net.body[0].out_channels
        return (conv_params(1, w, 3) + (net.n - 2) * conv_params(w, w, 3)
                + conv_params(w, net.factor ** 2, 3))
    if isinstance(net, VDSRCNN):
        w = net.body[0].out_channels
        return conv_params(1, w, 3) + (net.n - 2) * conv_params(w, w, 3) + conv_params(w, 1, 3)
    if isinstance(net, RED):
        w = net.encoder[0].out_channels
        return (conv_params(1, w, 3) + (net.n - 2) * conv_params(w, w, 3)
                + conv_params(w, 1, 3))
    if isinstance(net, (MSNET, MSRCNN)):
        w, k = net.width, int(math.log2(net.factor))
        convs = conv_params(1, w, 3) + (net.n * k - 1) * conv_params(w, w, 3)
        up = conv_params(w, w, 4) if net.up == "d" else conv_params(w, 4 * w, 3)
        return convs + k * up + conv_params(w, 1, 3)
    raise AssertionError(net)


@pytest.mark.parametrize("factor", FACTORS)
def test_parameter_counts(factor):
    for net in _nets(factor):
        assert count_parameters(net) == expected_count(net), net
    # the thesis's networks at full width
    assert count_parameters(SRCNN(4)) == 8129
    assert count_parameters(MSRCNN(5, "d", True, 4)) == expected_count(MSRCNN(5, "d", True, 4))
    assert count_parameters(MSRCNN(5, "d", True, 4)) == 464769
    assert count_parameters(VDSRCNN(20, 4)) == 665921


def _zero_last(net):
    last = [m for m in net.modules() if getattr(m, "_is_output", False)]
    assert len(last) == 1
    nn.init.zeros_(last[0].weight)
    nn.init.zeros_(last[0].bias)


@pytest.mark.parametrize("factor", FACTORS)
def test_residual_variants_are_bicubic_when_last_layer_is_zero(factor):
    x = torch.rand(1, 1, 6, 9) * 0.6 + 0.2
    for net in [ESPCNN(3, factor, True, width=8), VDSRCNN(4, factor, 8), RED(4, factor, 8),
                MSRCNN(2, "p", True, factor, 8), MSRCNN(2, "d", True, factor, 8)]:
        assert net.residual
        _zero_last(net)
        with torch.no_grad():
            torch.testing.assert_close(net(x), bicubic(x, factor), rtol=0, atol=1e-6)
    for net in [SRCNN(factor), MSNET(factor, 8), MSRCNN(2, "d", False, factor, 8)]:
        _zero_last(net)
        with torch.no_grad():
            assert torch.count_nonzero(net(x)) == 0


def test_bicubic_is_the_matlab_baseline():
    rng = np.random.default_rng(0)
    s = rng.random((2, 1, 9, 7))
    for f in FACTORS:
        up = bicubic(torch.from_numpy(s), f).numpy()
        for k in range(2):
            np.testing.assert_allclose(up[k, 0], upsample(s[k, 0], f, "bicubic"), atol=1e-12)
    # Keys' a = -0.5 kernel at one interior pixel: x = 21 (0-based) of factor 4 sits at
    # u = (21 + 0.5)/4 - 0.5 = 4.875 (0-based input coordinate)
    u = 4.875
    taps = np.arange(3, 7)
    t = np.abs(u - taps)
    k = np.where(t <= 1, 1.5 * t ** 3 - 2.5 * t ** 2 + 1, -0.5 * t ** 3 + 2.5 * t ** 2 - 4 * t + 2)
    row = torch.from_numpy(np.tile(s[0, 0, 4:5, :], (9, 1)))[None, None]
    col = bicubic(row, 4)[0, 0, 10].numpy()   # constant along rows
    np.testing.assert_allclose(col[21], (k * s[0, 0, 4, taps]).sum(), atol=1e-12)


def test_pixel_shuffle_layout_of_espcnn():
    """Channel c = r*i + j of the last conv lands at sub-pixel (i, j) (Fig. 3.5)."""
    r = 4
    z = torch.arange(r * r, dtype=torch.float32).reshape(1, r * r, 1, 1)
    out = F.pixel_shuffle(z, r)[0, 0]
    for i in range(r):
        for j in range(r):
            assert out[i, j] == r * i + j


def test_orthogonal_init_and_zero_bias():
    net = MSRCNN(2, "d", True, 4, width=16)
    for m in net.modules():
        if isinstance(m, (nn.Conv2d, nn.ConvTranspose2d)):
            assert torch.count_nonzero(m.bias) == 0
            w = m.weight.detach().flatten(1)
            rows, cols = w.shape
            gram = w @ w.T if rows <= cols else w.T @ w
            g = gram.diagonal().mean()
            torch.testing.assert_close(gram, g * torch.eye(gram.shape[0]), atol=1e-4, rtol=0)


def test_red_skips_connect_mirrored_depths():
    """RED(8): the output of encoder layer 2 joins the decoder input after layer 6 (= 8 - 2)."""
    net = RED(8, 2, width=3)
    x = torch.rand(1, 1, 5, 5)
    up = bicubic(x, 2)
    e, h = [], up
    for conv in net.encoder:
        h = F.relu(conv(h))
        e.append(h)
    d = net.decoder
    g = F.relu(d[0](e[3]))                 # layer 5 (its input is e_4 itself)
    g = F.relu(d[1](g))                    # layer 6
    g = F.relu(d[2](g + e[1]))             # layer 7: input after 6 layers + e_2
    g = d[3](g)                            # layer 8
    with torch.no_grad():
        torch.testing.assert_close(net(x), up + g)


@pytest.mark.parametrize("factor", [2, 4])
def test_local_mean_normalisation(factor):
    """f = g(s - mean s) + up(mean s): shift-equivariant, bicubic with a zero last layer."""
    torch.manual_seed(0)
    x = torch.rand(2, 1, 9, 11, dtype=torch.float64)
    for net in [MSRCNN(2, "d", True, factor, 8, local_mean=7), ESPCNN(3, factor, False, 8,
                                                                      local_mean=3),
                VDSRCNN(3, factor, 4, local_mean=5), SRCNN(factor, local_mean=7)]:
        net = net.double()
        with torch.no_grad():
            torch.testing.assert_close(net(x + 3.0), net(x) + 3.0)   # any constant offset
        _zero_last(net)
        if net.residual:
            with torch.no_grad():
                torch.testing.assert_close(net(x), bicubic(x, factor))
    net = MSRCNN(1, "d", True, 2, 4, local_mean=3).double()
    m = F.avg_pool2d(F.pad(x, (1, 1, 1, 1), mode="replicate"), 3, stride=1)
    with torch.no_grad():
        torch.testing.assert_close(net.features(x), net._trunk(x - m))
    with pytest.raises(ValueError, match="local_mean"):
        MSRCNN(local_mean=4)


def test_features_and_head_compose_to_forward():
    net = MSRCNN(2, "d", True, 2, width=8)
    x = torch.rand(1, 1, 9, 9)
    with torch.no_grad():
        feat = net.features(x)
        assert feat.shape == (1, 8, 18, 18)
        torch.testing.assert_close(net(x), net.head(feat) + bicubic(x, 2))


@pytest.mark.parametrize("cls,factor", [(MSRCNN, 8), (MSRCNN, 16), (MSNET, 8)])
def test_grow_factor_repeats_the_last_stage(cls, factor):
    """grow_factor: the grown trunk is the x4 trunk followed by its last stage once per new
    doubling; the head and the residual path are the new factor's."""
    torch.manual_seed(0)
    net = cls(factor=4, width=6, local_mean=3) if cls is MSRCNN else cls(factor=4, width=6)
    grown = grow_factor(net, factor)
    assert type(grown) is cls and grown.factor == factor and grown.training
    x = torch.rand(2, 1, 7, 9)
    with torch.no_grad():
        h = net.features(x)
        for _ in range(int(math.log2(factor)) - 2):
            h = net.stages[-1](h)
        torch.testing.assert_close(grown.features(x), h, rtol=0, atol=0)
        assert grown(x).shape == (2, 1, 7 * factor, 9 * factor)
    # a copy, not shared storage
    grown.stages[-1][0].weight.data.add_(1.0)
    assert not torch.equal(grown.stages[-1][0].weight, net.stages[-1][0].weight)
    with pytest.raises(ValueError, match="exceed"):
        grow_factor(net, 4)
    with pytest.raises(ValueError, match="x2 network"):
        grow_factor(MSRCNN(factor=2, width=4), 4)
    with pytest.raises(TypeError, match="MSNET or MSRCNN"):
        grow_factor(SRCNN(factor=4), 8)


def test_receptive_field_bounds_the_influence_of_a_pixel():
    """Changing one input pixel changes no output farther away than the receptive field."""
    torch.manual_seed(0)
    for net in [MSRCNN(2, "d", True, 4, 8), MSRCNN(2, "p", True, 4, 8), ESPCNN(3, 4, width=8),
                VDSRCNN(3, 2, 8), SRCNN(2)]:
        rf = receptive_field(net)
        x = torch.rand(1, 1, 40, 40)
        x2 = x.clone()
        x2[0, 0, 20, 20] += 1.0
        with torch.no_grad():
            d = (net(x2) - net(x)).abs()[0, 0] > 0
        ys, xs = torch.nonzero(d, as_tuple=True)
        f = net.factor
        # output pixel (y, x) sits at input coordinate (y + .5)/f - .5
        reach = max(float(((ys + 0.5) / f - 0.5 - 20).abs().max()),
                    float(((xs + 0.5) / f - 0.5 - 20).abs().max()))
        assert reach <= rf, (net, reach, rf)


@pytest.mark.parametrize("bad", [3, 1, 32, 4.0, True])
def test_bad_factor(bad):
    with pytest.raises(ValueError, match="factor"):
        MSRCNN(factor=bad)


def test_bad_arguments():
    with pytest.raises(ValueError, match="up"):
        MSRCNN(5, "x")
    with pytest.raises(ValueError, match="even"):
        RED(11)
    with pytest.raises(ValueError, match="n must"):
        ESPCNN(1)
    with pytest.raises(ValueError, match="name must be one of"):
        build_network("UNET", 4)
    with pytest.raises(ValueError, match=r"\(B, 1, h, w\)"):
        MSRCNN(2, width=4)(torch.rand(1, 2, 8, 8))
    with pytest.raises(TypeError, match="Tensor"):
        MSRCNN(2, width=4)(np.zeros((1, 1, 8, 8)))
