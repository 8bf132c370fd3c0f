from __future__ import annotations

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from tactile_data.torch import Compose, Contrast, GaussianNoise, Normalize


@given(st.sampled_from([0.4, 0.6, 0.8, 1.0, 1.7]), st.integers(0, 255))
def test_contrast_is_the_papers_formula_in_0_255_terms(alpha, level):
    x = torch.full((3, 3, 2, 2), level / 255)
    assert torch.allclose(Contrast(alpha)(x) * 255, torch.full_like(x, 255 * (level / 255) ** alpha), atol=1e-3)


@settings(deadline=None, max_examples=25)
@given(st.sampled_from([0.02, 0.04, 0.06, 0.08]), st.integers(0, 2**31))
def test_noise_sigma_is_drawn_once_per_item_from_0_to_beta_times_255(beta, seed):
    x = torch.full((3, 3, 64, 64), 0.5)
    noisy = GaussianNoise(beta)(x, torch.Generator().manual_seed(seed))
    generator = torch.Generator().manual_seed(seed)  # the same draws, by hand
    sigma = torch.rand((), generator=generator).item() * beta
    expected = (x + sigma * torch.randn(x.shape, generator=generator)).clamp(0, 1)
    assert torch.equal(noisy, expected)
    assert 0 <= (noisy - x).std().item() * 255 <= beta * 255 * 1.05
    per_frame = (noisy - x).reshape(9, -1).std(dim=1)  # one sigma shared by the nine frames
    assert (per_frame.max() - per_frame.min()).item() < 0.25 * max(sigma, 1e-3) + 1e-3


def test_noise_stays_in_range_and_compose_passes_one_generator():
    x = torch.rand(3, 3, 8, 8)
    chain = Compose([Contrast(0.6), GaussianNoise(0.08), Normalize(0.5, 0.25)])
    a = chain(x, torch.Generator().manual_seed(1))
    b = chain(x, torch.Generator().manual_seed(1))
    assert torch.equal(a, b) and not torch.equal(a, chain(x, torch.Generator().manual_seed(2)))
    assert a.min() >= -2 and a.max() <= 2  # [0, 1] after the noise's clip, then normalised
    with pytest.raises(ValueError):
        Contrast(0)
    with pytest.raises(ValueError):
        GaussianNoise(-0.1)
