from __future__ import annotations

import itertools

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from tactile_data.models import NDConv3d, window_abs_sum


def reference(x: torch.Tensor, weight: torch.Tensor, eps: float) -> torch.Tensor:
    """Eq. 2-4 written out: per output position, channel and window neighbour."""
    b, c, t, h, w = x.shape
    o, _, k, _, _ = weight.shape
    r = k // 2
    out = torch.zeros(b, o, t - k + 1, h - k + 1, w - k + 1, dtype=x.dtype)
    for n, i, j, m in itertools.product(range(b), range(t - k + 1), range(h - k + 1), range(w - k + 1)):
        for ch in range(c):
            window = x[n, ch, i:i + k, j:j + k, m:m + k]
            psi = x[n, ch, i + r, j + r, m + r] - window  # I(centre) - I(neighbour)
            theta = psi / (psi.abs().sum() + eps)
            out[n, :, i, j, m] += (weight[:, ch] * theta).sum(dim=(1, 2, 3))
    return out


@settings(deadline=None, max_examples=15)
@given(st.integers(1, 3), st.integers(1, 3), st.integers(2, 3), st.integers(0, 2**16))
def test_ndconv_matches_the_equations(channels, out_channels, k, seed):
    torch.manual_seed(seed)
    layer = NDConv3d(channels, out_channels, k).double()
    x = torch.rand(2, channels, k + 1, k + 2, k + 1, dtype=torch.float64)
    torch.testing.assert_close(layer(x), reference(x, layer.weight.detach(), layer.eps), rtol=1e-10, atol=1e-12)


def test_gradients_in_float64():
    torch.manual_seed(0)
    layer = NDConv3d(2, 2, 3, padding=1, bias=True).double()  # a 3 x 3 image: corners, edges and a centre
    x = torch.rand(1, 2, 3, 3, 3, dtype=torch.float64, requires_grad=True)
    weight = layer.weight.detach().clone().requires_grad_()
    assert torch.autograd.gradcheck(lambda x, w: _with_weight(layer, x, w), (x, weight))
    assert torch.autograd.gradcheck(lambda x: window_abs_sum(x, 3), (torch.rand(1, 1, 4, 4, 5, dtype=torch.float64,
                                                                              requires_grad=True),))


def _with_weight(layer: NDConv3d, x: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    return torch.func.functional_call(layer, {"weight": weight, "bias": layer.bias}, (x,))


@given(st.floats(0.1, 50), st.floats(-100, 100))
@settings(deadline=None, max_examples=20)
def test_invariant_to_gain_and_offset(a, b):
    torch.manual_seed(1)
    layer = NDConv3d(1, 4, 3, padding=1, eps=1e-9).double()
    x = torch.rand(1, 1, 3, 8, 8, dtype=torch.float64) + 0.1
    torch.testing.assert_close(layer(a * x + b), layer(x), rtol=1e-6, atol=1e-6)


def test_shapes_and_a_flat_window_gives_zero():
    layer = NDConv3d(1, 8, 3, padding=1)
    x = torch.rand(4, 1, 3, 32, 32)
    assert layer(x).shape == (4, 8, 3, 32, 32) and NDConv3d(1, 8, 3)(x).shape == (4, 8, 1, 30, 30)
    assert torch.equal(layer(torch.full((1, 1, 3, 5, 5), 0.7)), torch.zeros(1, 8, 3, 5, 5))
    with pytest.raises(ValueError, match="kernel_size must be at least 2"):
        NDConv3d(1, 1, 1)
