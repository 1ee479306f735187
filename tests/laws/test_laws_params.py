"""Law parameters are declared once; the profile refuses a bad law when it loads, naming the file,
the key and the bad value (and so does every command that loads it)."""

import math
import operator
import subprocess
import sys

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ncpost.errors import BadInput
from ncpost.laws import LAWS, Law, Param, Settings, register
from ncpost.profile import load_profile

DECLARED = [(law, key) for law, cls in LAWS.items() for key in cls.PARAMS]


@pytest.mark.parametrize(("law", "key"), DECLARED)
@given(value=st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                       st.integers(-20, 20).map(float), st.sampled_from([0.0, 1.0, 2.0, 0.5])))
@settings(max_examples=40, deadline=None)
def test_a_value_is_accepted_exactly_when_the_declaration_allows_it(law, key, value):
    """The one declaration decides; the refusal quotes the value and the declared rule."""
    param = LAWS[law].PARAMS[key]
    bounds = ((param.gt, operator.gt), (param.ge, operator.ge), (param.lt, operator.lt),
              (param.le, operator.le), (0.0 if param.not_zero else None, operator.ne))
    allowed = math.isfinite(value) and all(test(value, bound) for bound, test in bounds
                                           if bound is not None)
    allowed = allowed and (not param.whole or value.is_integer())
    if allowed:
        assert LAWS[law](Settings(), **{key: value}).params[key] == value
        return
    with pytest.raises(BadInput) as info:
        LAWS[law](Settings(), **{key: value})
    assert info.value.key == key
    assert f"(got {value!r})" in info.value.problem
    assert param.rule(key) in info.value.problem


def test_rules_read_as_written():
    assert Param(1.0, "x", gt=0, lt=2).rule("rho") == "0 < rho < 2"
    assert Param(1.0, "x", gt=0, le=1).rule("lam") == "0 < lam <= 1"
    assert Param(1.0, "x", ge=0).rule("drift") == "drift >= 0"
    assert Param(1.0, "x", gt=0).rule("noise") == "noise > 0"
    assert Param(1.0, "x", not_zero=True).rule("g") == "g != 0"
    assert Param(3.0, "x", ge=1, le=9, whole=True).rule("n") == "1 <= n <= 9, a whole number"
    assert LAWS["smtilc"].PARAMS["rho"].describe("rho") == (
        "PPD estimator step size (Eq. 14) (0 < rho < 2)")


def write(tmp_path, text):
    path = tmp_path / "x.toml"
    path.write_text(text, encoding="utf-8")
    return path


@pytest.mark.parametrize(("law_section", "key", "words"), [
    ('name = "smtilc"\n[law.params]\nrho = 5', "law.params.rho",
     "rho must satisfy 0 < rho < 2 (got 5.0)"),
    ('name = "robust"\n[law.params]\nfilters = 2.5', "law.params.filters",
     "filters must satisfy 1 <= filters <= 9, a whole number (got 2.5)"),
    ('name = "smtilc"\n[law.params]\nrhoo = 1', "law.params.rhoo",
     "law 'smtilc' has no parameter 'rhoo' (it has: rho, mu, alpha, beta, phi, phi_min)"),
    ('name = "smtilc"\n[law.params]\nrho = "x"', "law.params.rho", "(got 'x')"),
    ('name = "smtlic"', "law.name",
     "unknown law 'smtlic' (known: " + ", ".join(LAWS) + ")"),
])
def test_the_profile_refuses_a_bad_law_when_it_loads(tmp_path, law_section, key, words):
    path = write(tmp_path, f"[law]\n{law_section}\n")
    with pytest.raises(BadInput) as info:
        load_profile(path)
    assert info.value.source == str(path)
    assert info.value.key == key
    assert words in info.value.problem
    assert info.value.one_line().startswith(f"{path}: key '{key}': ")


@pytest.mark.slow
def test_rewrite_refuses_a_profile_with_a_bad_law(tmp_path):
    """Every command loads the profile; `rewrite` used to write the program and exit 0."""
    path = write(tmp_path, '[law]\nname = "smtilc"\n[law.params]\nrho = 5\n')
    program = tmp_path / "p.nc"
    program.write_text("G1 X10.0\nM30\n", encoding="ascii")
    out = tmp_path / "out.nc"
    done = subprocess.run(
        [sys.executable, "-m", "ncpost", "rewrite", str(program), "--offset", "0.001",
         "--profile", str(path), "-o", str(out)],
        capture_output=True, text=True, timeout=60, check=False)
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [
        f"ncpost: {path}: key 'law.params.rho': rho must satisfy 0 < rho < 2 (got 5.0)"]
    assert not out.exists()


class Halving(Law):
    name = "halving_test_law"
    PARAMS = {"share": Param(0.5, "share of the error corrected", gt=0, le=1)}

    def _propose(self, measured, error, applied):
        return applied + self.params["share"] * error, "half"


def test_a_registered_law_is_known_to_the_profile(tmp_path):
    path = write(tmp_path, f'[law]\nname = "{Halving.name}"\n[law.params]\nshare = 2\n')
    with pytest.raises(BadInput, match="unknown law"):
        load_profile(path)
    register(Halving)
    try:
        with pytest.raises(BadInput) as info:
            load_profile(path)
        assert info.value.key == "law.params.share"
        assert "(got 2.0)" in info.value.problem
        path.write_text(f'[law]\nname = "{Halving.name}"\n', encoding="utf-8")
        assert load_profile(path).law.name == Halving.name
    finally:
        LAWS.pop(Halving.name)
