"""Quantiles of the chi-square and F distributions, from scipy.special (scipy.stats
costs half a second to import, for three functions); element-wise over arrays."""
from __future__ import annotations


def chi2_isf(p, dof):
    """x with P(chi-square(dof) > x) = p: P(chi-square(dof) < x) = P(dof/2, x/2), the
    regularised lower incomplete gamma function (Abramowitz & Stegun 26.4.19)."""
    from scipy.special import gammainccinv
    return 2 * gammainccinv(0.5 * dof, p)


def chi2_ppf(p, dof):
    """x with P(chi-square(dof) < x) = p."""
    from scipy.special import gammaincinv
    return 2 * gammaincinv(0.5 * dof, p)


def f_isf(p, dfn, dfd):
    """x with P(F(dfn, dfd) > x) = p: from the regularised incomplete beta function, F =
    (dfd / dfn) b / (1 - b) with b the Beta(dfn/2, dfd/2) quantile at 1 - p
    (Abramowitz & Stegun 26.6.2)."""
    from scipy.special import betainccinv
    b = betainccinv(0.5 * dfn, 0.5 * dfd, p)
    return dfd / dfn * b / (1 - b)


def chi2_sf(x, dof):
    """P(chi-square(dof) > x): the regularised upper incomplete gamma function Q(dof/2, x/2)."""
    from scipy.special import gammaincc
    return gammaincc(0.5 * dof, 0.5 * x)


def matched_chi2_isf(p, mean, variance):
    """x with P(S > x) ~ p for a sum S of independent terms of the given total mean and
    variance, S taken as a scaled chi-square a chi-square(k) of the same two moments
    (Satterthwaite's approximation: a = variance / (2 mean), k = 2 mean^2 / variance);
    chi-square's own quantile when variance = 2 mean."""
    scale, dof = variance / (2 * mean), 2 * mean * mean / variance
    return scale * chi2_isf(p, dof)
