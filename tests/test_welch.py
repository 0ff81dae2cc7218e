"""Our Welch spectrum and quantiles against scipy's (scipy.signal and scipy.stats, which
the twin no longer imports for them: half a second each)."""
import numpy as np
import pytest
from scipy import signal, stats

from twin.analysis.quantiles import chi2_isf, chi2_ppf, f_isf
from twin.analysis.welch import welch


@pytest.mark.filterwarnings("ignore:nperseg = 50000 is greater:UserWarning", "ignore:nperseg=50000:UserWarning")
@pytest.mark.parametrize("options", [
    {"nperseg": 4096, "average": "median"},
    {"nperseg": 4096, "average": "median", "window": "blackmanharris"},
    {"nperseg": 1024, "noverlap": 0},
    {"nperseg": 1023, "noverlap": 0},
    {"nperseg": 50000},                         # longer than the record: one segment of all of it
])
def test_welch_is_scipys(options):
    x = np.random.default_rng(3).normal(size=(4, 30001)) + np.sin(0.3 * np.arange(30001))
    f_ref, p_ref = signal.welch(x, fs=5000.0, axis=-1, **options)
    mine = {("window_name" if k == "window" else k): v for k, v in options.items()}
    f, p = welch(x, 5000.0, **mine)
    np.testing.assert_allclose(f, f_ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(p, p_ref, rtol=1e-12, atol=1e-15 * p_ref.max())


def test_quantiles_are_scipys():
    for p, k in ((1e-6, 1), (1e-6, 5), (1e-3 / 8000, 896), (0.05, 2)):
        assert chi2_isf(p, k) == pytest.approx(stats.chi2.isf(p, k), rel=1e-10)
        assert chi2_ppf(p, k) == pytest.approx(stats.chi2.ppf(p, k), rel=1e-10)
    np.testing.assert_allclose(chi2_isf(1e-4, np.array([10, 448])), stats.chi2.isf(1e-4, [10, 448]), rtol=1e-10)
    for p, a, b in ((1e-4, 9, 310), (0.01, 2, 5), (1e-4, 40, 4000)):
        assert f_isf(p, a, b) == pytest.approx(stats.f.isf(p, a, b), rel=1e-9)
