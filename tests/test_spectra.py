"""The padded spectrum (twin.analysis.signals.padded_amplitude), computed in parts past
SPLIT_POINTS to bound its memory, against numpy's whole transform."""
import numpy as np
import pytest

from twin.analysis.signals import SPLIT_POINTS, padded_amplitude


def reference(z, w, n, shift, one_sided):
    full = np.abs(np.fft.fft(z * w, n)) / np.sum(w)
    if one_sided:
        return full[:n // 2 + 1]
    return np.fft.fftshift(full) if shift else full


@pytest.mark.parametrize("N, n", [(3000, 2 * SPLIT_POINTS), (100, 255), (5, 5), (4096, 4096)])
@pytest.mark.parametrize("complex_input", [True, False])
def test_the_parts_give_numpys_transform(N, n, complex_input):
    rng = np.random.default_rng(N)
    z = rng.normal(size=N) + (1j * rng.normal(size=N) if complex_input else 0.0)
    z = z + 3.0 * np.exp(2j * np.pi * 0.0137 * np.arange(N))     # a line well above the rest
    w = np.hanning(N) if N > 2 else np.ones(N)
    for shift, one_sided in ((False, False), (True, False), (False, not complex_input)):
        got = padded_amplitude(z, w, n, shift=shift, one_sided=one_sided)
        want = reference(z, w, n, shift, one_sided)
        assert got.shape == want.shape
        assert np.max(np.abs(got - want)) <= 1e-13 * np.max(want)
