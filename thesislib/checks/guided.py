"""Checkers for the exercises of notebook 03-06 (guided depth super-resolution, §3.4.6)."""
from __future__ import annotations

from typing import Callable

import numpy as np
import torch

from thesislib.checks._core import check, check_close, passed

__all__ = ["exercise_luma", "exercise_guide_edge_weight", "exercise_inverse_net_parameters"]


def exercise_luma(luma: Callable) -> None:
    """Check ``luma(rgb) -> g``: the guidance intensity of an 8-bit colour view.

    .. math:: g = (0.2126\\, R + 0.7152\\, G + 0.0722\\, B) / 255 \\in [0, 1]

    Random uint8 images (and pure red/green/blue ones) drawn here; compared with
    :func:`thesislib.depth.guided.guide_intensity`.

    Raises
    ------
    thesislib.checks.ExerciseError
        If the intensity differs (channel order, weights, scale).
    """
    from thesislib.depth.guided import guide_intensity
    rng = np.random.default_rng()
    cases = [rng.integers(0, 256, (int(rng.integers(3, 9)), int(rng.integers(3, 9)), 3))
             .astype(np.uint8) for _ in range(3)]
    for c in range(3):
        pure = np.zeros((2, 3, 3), np.uint8)
        pure[..., c] = 255
        cases.append(pure)
    for img in cases:
        got = np.asarray(luma(img.copy()), dtype=float)
        check(got.shape == img.shape[:2], f"the intensity has one value per pixel: expected shape "
                                          f"{img.shape[:2]}, got {got.shape}")
        check_close(got, guide_intensity(img), name="intensity (Rec. 709 luma / 255)",
                    rtol=1e-9, atol=1e-9)
    passed("guidance intensity of a colour view")


def exercise_guide_edge_weight(edge_weight: Callable) -> None:
    """Check ``edge_weight(g, di, dj, sigma_g)``: the guide factor of Eq. (3.31) on one edge.

    .. math:: w[i, j] = \\exp\\big(-|g[i + d_i, j + d_j] - g[i, j]| / \\sigma_g\\big),
              \\qquad w = 1 \\text{ where the neighbour lies outside the image}

    For every half-plane offset of :math:`\\nabla_{\\mathcal N}` (n = 3, 5) on random images,
    compared with :func:`thesislib.depth.guided.guided_weights`.

    Raises
    ------
    thesislib.checks.ExerciseError
        If a weight differs (direction of the offset, the border, the sign of the exponent).
    """
    from thesislib.depth.guided import guided_weights
    from thesislib.variational.nonlocal_grad import half_plane_offsets
    rng = np.random.default_rng()
    for n in (3, 5):
        g = rng.uniform(0.0, 1.0, (int(rng.integers(6, 11)), int(rng.integers(6, 11))))
        sg = float(rng.uniform(0.05, 0.5))
        ref = guided_weights(None, torch.from_numpy(g)[None], n, sigma_g=sg)[0].numpy()
        for k, (di, dj) in enumerate(half_plane_offsets(n)):
            got = np.asarray(edge_weight(g.copy(), di, dj, sg), dtype=float)
            check_close(got, ref[k], name=f"weight of edge (di, dj) = ({di}, {dj}), n = {n}",
                        rtol=1e-9, atol=1e-12)
    passed("guide factor of the regularisation weights (Eq. 3.31)")


def exercise_inverse_net_parameters(count: Callable) -> None:
    """Check ``count(n, factor, width, guide_width, P)``: parameters of Guided Inverse Net(n).

    .. math:: |\\text{GIN}(n)| = P + 10c + ((L+1)n - 1)(9c^2 + c) + 9cwL + 9c,
              \\quad L = \\log_2 f

    with :math:`P` the depth part's (MSRCNN's) count; compared with the count of the
    constructed network for sizes drawn here.

    Raises
    ------
    thesislib.checks.ExerciseError
        If a count differs (the message gives the network's).
    """
    from thesislib.depth.guided import GuidedInverseNet
    from thesislib.depth.networks import count_parameters
    rng = np.random.default_rng()
    seen = set()
    for _ in range(5):
        n, f = int(rng.integers(1, 6)), int(rng.choice([2, 4, 8]))
        w, c = int(rng.integers(2, 9)), int(rng.integers(1, 7))
        seen.add(f)
        m = GuidedInverseNet(n, f, n=1, width=w, guide_width=c, local_mean=0)
        P = count_parameters(m.net)
        want = count_parameters(m)
        got = count(n, f, w, c, P)
        check(isinstance(got, (int, np.integer)) and int(got) == want,
              f"Guided Inverse Net({n}), x{f}, width {w}, guide width {c}, P = {P}: the network "
              f"has {want} parameters, got {got!r}")
    passed("parameters of Guided Inverse Net(n)")
