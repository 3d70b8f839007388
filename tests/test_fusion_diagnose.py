"""The error breakdown of thesislib.fusion.diagnose: shares partition the MAE of Eq. (4.22)."""
from __future__ import annotations

import pytest
import torch

from thesislib.fusion import diagnose, metrics


def test_error_breakdown_shares_partition_the_mae_and_match_the_metric():
    g = torch.Generator().manual_seed(0)
    tau = 0.2
    t = (torch.rand(8, 8, 8, generator=g, dtype=torch.float64) * 3 - 1.5).clamp(-1, 1) * tau
    f = (t + 0.1 * torch.randn(t.shape, generator=g, dtype=torch.float64)).clamp(-tau, tau)
    x = torch.where(torch.rand(t.shape, generator=g) < 0.3, torch.full_like(t, -tau), t)
    d = diagnose.error_breakdown(f, t, x, tau)
    assert d["mae"] == pytest.approx(metrics.mae_mm(f, t), rel=1e-12)
    assert d["input_mae"] == pytest.approx(metrics.mae_mm(x, t), rel=1e-12)
    assert d["share_band"] + d["share_free"] + d["share_inside"] == pytest.approx(1.0, abs=1e-12)
    assert d["fraction_band"] + d["fraction_free"] + d["fraction_inside"] == pytest.approx(1.0, abs=1e-12)
    band = t.abs() < tau
    assert d["share_band"] == pytest.approx(float((f - t).abs()[band].sum() / (f - t).abs().sum()), rel=1e-12)
    assert 0 < d["share_input_minus_tau"] < 1 and 0 <= d["share_gross"] <= 1
    exact = diagnose.error_breakdown(t, t, x, tau)
    assert exact["mae"] == 0 and exact["share_band"] == 0
    with pytest.raises(ValueError, match="same shape"):
        diagnose.error_breakdown(f, t[:4], x, tau)
    with pytest.raises(ValueError, match="tau"):
        diagnose.error_breakdown(f, t, x, 0.0)
