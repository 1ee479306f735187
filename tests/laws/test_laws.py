"""Each law's arithmetic, checked by hand on a few parts (paper profile: X steps of 0.0002 mm)."""

import json

import pytest

from ncpost.errors import BadInput
from ncpost.laws import LAWS, Settings, law_from_state, make_law
from ncpost.profile import load_profile

PROFILE = load_profile()


def law(name, **params):
    return make_law(PROFILE, name, params)


def test_contract_law_names_are_registered():
    assert {"none", "smtilc", "ptype", "pdtype", "ewma", "dewma", "nullband"} <= set(LAWS)


def test_smtilc_eq27_by_hand():
    """phi=1, a=b=10: com+ = com + E - (22 E - E_prev)/121."""
    s = law("smtilc")
    d1 = s.update(9.440, 0.0)  # E1 = -0.005
    expected = 0.0 + -0.005 - (22 * -0.005 - 0.0) / 121
    assert d1.action == "compensate"
    assert abs(d1.compensation_next - expected) <= 0.0001  # rounded to 0.0002 steps
    assert d1.compensation_next == -0.0040
    d2 = s.update(9.439, -0.004)  # E2 = -0.004, E1 = -0.005
    step = -0.004 - (22 * -0.004 - -0.005) / 121
    assert d2.compensation_next == pytest.approx(round((-0.004 + step) / 0.0002) * 0.0002)


def test_smtilc_ppd_estimate_follows_eq14():
    s = law("smtilc", mu=0.0001)  # small mu so the estimate visibly moves
    s.update(9.445, 0.0)
    s.update(9.440, -0.008)  # Delta D = -0.005, Delta u = -0.008
    phi = 1 + (-0.005 - 1 * -0.008) * -0.008 / (0.0001 + 0.008**2)
    assert s.phi_hat == pytest.approx(phi)


def test_smtilc_resets_a_collapsed_estimate():
    s = law("smtilc", mu=0.00001)
    s.update(9.445, 0.0)
    # 0.01 more compensation, yet the part came out 0.01 smaller: Eq. 14 gives phi = -0.82
    s.update(9.435, 0.01)
    assert s.phi_hat == 1.0
    # a milder surprise only lowers it: 1 + (0.002 - 0.01) * 0.01 / 0.00011
    s2 = law("smtilc", mu=0.00001)
    s2.update(9.445, 0.0)
    s2.update(9.447, 0.01)
    assert s2.phi_hat == pytest.approx(1 - 0.008 * 0.01 / 0.00011)


def test_dead_band_is_inclusive_and_exact():
    """|E| = e_lim exactly holds; float subtraction (9.435-9.438) would say 0.0030000000000001."""
    assert law("smtilc").update(9.438, 0.0).action == "hold"
    assert law("smtilc").update(9.4381, 0.0).action == "compensate"


def test_ptype_and_pdtype():
    p = law("ptype", L=0.5)
    assert p.update(9.441, 0.0).compensation_next == -0.003
    pd = law("pdtype", Kp=0.5, Kd=0.5)
    assert pd.update(9.441, 0.0).compensation_next == -0.006  # 0.5*-0.006 + 0.5*(-0.006 - 0)
    # second part: E=-0.004 -> 0.5*-0.004 + 0.5*(-0.004 - -0.006) = -0.001
    assert pd.update(9.439, -0.006).compensation_next == -0.007


def test_ewma_seeds_on_first_part_then_smooths():
    e = law("ewma", lam=0.5)
    assert e.update(9.445, 0.0).compensation_next == -0.01  # a = 9.445
    # a = 0.5*(9.439 - -0.01) + 0.5*9.445 = 9.447 -> u = -0.012
    assert e.update(9.439, -0.01).compensation_next == -0.012


def test_dewma_tracks_a_drift():
    d = law("dewma", lam1=0.5, lam2=0.5)
    com = 0.0
    for k in range(12):
        measured = 9.435 + 0.002 * k + com  # drifts 2 um per part
        com = d.update(measured, com).compensation_next
    assert d.drift == pytest.approx(0.002, abs=0.0003)


def test_nullband_upper_tolerance_refuses_to_learn():
    n = law("nullband")
    d = n.update(9.470, 0.0)  # 35 um off: a mis-loaded part
    assert d.action == "alarm" and d.compensation_next == 0.0
    assert "upper tolerance" in d.reason
    assert n.recent == []


def test_nullband_averages_like_a_gauge_computer():
    n = law("nullband", feedback=1.0, average=2, null_band=0.001)
    assert n.update(9.439, 0.0).compensation_next == -0.004
    # mean of E=-0.004 and E=-0.002 = -0.003
    assert n.update(9.437, -0.004).compensation_next == -0.007


def test_change_limit_and_absolute_limit():
    settings = Settings(c_max=0.002, com_limit=0.003)
    p = LAWS["ptype"](settings, L=1.0)
    d = p.update(9.445, 0.0)
    assert (d.action, d.compensation_next) == ("limit", -0.002)
    d = p.update(9.443, -0.002)
    assert d.action == "alarm" and d.compensation_next == -0.002
    assert "com_limit" in d.reason


def test_none_never_compensates():
    n = law("none")
    assert n.update(9.5, 0.0).compensation_next == 0.0


@pytest.mark.parametrize("name", sorted(set(LAWS)))
def test_state_round_trips_through_json(name):
    a = law(name)
    for value in (9.441, 9.430, 9.446):
        a.update(value, a.current)
    b = law_from_state(json.loads(json.dumps(a.state())))
    for value in (9.444, 9.428, 9.436):
        assert a.update(value, a.current) == b.update(value, b.current)


@pytest.mark.parametrize(
    ("name", "params", "key"),
    [("smtilc", {"rho": 2.0}, "rho"), ("ewma", {"lam": 0.0}, "lam"),
     ("nullband", {"average": 1.5}, "average"), ("ptype", {"K": 1.0}, "K")],
)
def test_bad_params_are_named(name, params, key):
    with pytest.raises(BadInput) as info:
        law(name, **params)
    assert info.value.key == key
