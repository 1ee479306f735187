"""Capability figures against values computed by hand."""

import math

import pytest

from ncpost.sim.capability import capability, wear_capability


def test_small_series_by_hand():
    # values 9.433, 9.435, 9.437, 9.439: mean 9.436, deviations -3,-1,1,3 um
    # sample variance = (9+1+1+9)e-6 / 3 = 6.6667e-6 -> sigma = 2.58199e-3
    c = capability([9.433, 9.435, 9.437, 9.439], desired=9.435, tolerance=0.005)
    assert c.parts == 4 and c.in_tolerance == 4 and c.share_in_tolerance == 1.0
    assert c.mean == pytest.approx(9.436)
    assert c.sigma == pytest.approx(0.00258199, rel=1e-5)
    assert c.cp == pytest.approx(0.010 / (6 * 0.00258199), rel=1e-5)  # 0.64550
    assert c.cpk == pytest.approx((9.440 - 9.436) / (3 * 0.00258199), rel=1e-5)  # 0.51640
    assert c.max_abs_error == 0.004


def test_part_on_the_limit_is_out():
    c = capability([9.430, 9.435, 9.440], desired=9.435, tolerance=0.005)
    assert c.in_tolerance == 1
    assert c.max_abs_error == 0.005


def test_constant_run_has_no_cp():
    c = capability([9.435, 9.435], desired=9.435, tolerance=0.005)
    assert c.sigma == 0.0 and c.cp is None and c.cpk is None


def sawtooth(levels, rate, scatter, length):
    """Each segment: level + rate * x + scatter pattern (+s, -s, +s, ...), exact by design."""
    values = []
    for level in levels:
        values += [level + rate * x + (scatter if x % 2 else -scatter) for x in range(length)]
    return values


def test_sawtooth_by_hand():
    """Three segments of 10 parts, 0.5 um per part, +-1 um around the line: the fit finds the
    rate; Cpk on the overall sigma says the machine is poor, the within index says it is not."""
    values = sawtooth([9.432, 9.431, 9.433], 0.0005, 0.001, 10)
    wear = wear_capability(values, 9.435, 0.005, starts=[10, 20])
    # the +-s pattern over x = 0..9 is itself a little correlated with x: take it out by hand
    xs = [x - 4.5 for x in range(10)]
    pattern = [0.001 if x % 2 else -0.001 for x in range(10)]
    slope_of_pattern = sum(x * p for x, p in zip(xs, pattern, strict=True)) / sum(x * x for x in xs)
    assert wear.segments == 3
    assert wear.rate == pytest.approx(0.0005 + slope_of_pattern, rel=1e-9)
    residuals = [p - slope_of_pattern * x for x, p in zip(xs, pattern, strict=True)]
    sigma = math.sqrt(3 * sum(r * r for r in residuals) / (30 - 3 - 1))
    assert wear.sigma_within == pytest.approx(sigma, rel=1e-9)
    assert wear.cp_within == pytest.approx(0.010 / (6 * sigma), rel=1e-9)
    assert wear.allowed_travel == pytest.approx(0.010 - 6 * sigma)
    assert wear.travel == pytest.approx(9.433 - 9.431 + 9 * wear.rate, rel=1e-6)
    assert wear.applies
    assert wear.cp_within > 1.5 > capability(values, 9.435, 0.005).cpk


def test_no_dressing_no_sawtooth_index():
    """A drift without a dressing is not a sawtooth: Cpk is the index that applies."""
    values = sawtooth([9.432], 0.0005, 0.001, 30)
    assert not wear_capability(values, 9.435, 0.005).applies
    flat = sawtooth([9.435, 9.435], 0.0, 0.001, 10)
    assert not wear_capability(flat, 9.435, 0.005, starts=[10]).applies
    assert wear_capability([9.435, 9.436, 9.434], 9.435, 0.005, starts=[1]) is None
