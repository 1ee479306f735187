"""[[feature]] tables: each feature's own size, tolerance, axis factor and law; a profile
without them is one feature `main` from the top-level keys; every bad value is one line naming
the file, the key and the value."""

from __future__ import annotations

from pathlib import Path

import pytest

from ncpost.errors import BadInput
from ncpost.laws import make_law
from ncpost.profile import (
    MAIN_FEATURE,
    PROFILE_DIR,
    Feature,
    LawSettings,
    Profile,
    load_profile,
    profile_from_dict,
)

SHAFT = PROFILE_DIR / "stepped_shaft_fanuc.toml"


def test_a_profile_without_features_is_one_feature_main_of_the_top_level_keys() -> None:
    for profile in (Profile(), load_profile(), load_profile("insert_grinder_sinumerik")):
        [main] = profile.features
        assert main == Feature(MAIN_FEATURE, profile.process.desired, profile.process.tolerance,
                               profile.axis.axis_per_dimension, profile.law)
        assert not profile.has_features
        assert profile.for_feature(MAIN_FEATURE) is profile


def test_the_shipped_stepped_shaft_has_three_diameters_each_with_its_own_values() -> None:
    profile = load_profile(SHAFT)
    assert profile.feature_names == ("od1", "od2", "od3")
    od1, od2, od3 = profile.features
    assert (od1.desired, od2.desired, od3.desired) == (20.0, 25.0, 30.0)
    assert (od1.tolerance, od3.tolerance) == (0.005, 0.008)
    assert (od1.law.name, od2.law.name, od3.law.name) == ("smtilc", "robust", "ewma")
    assert od1.law == profile.law  # no [feature.law]: the top-level [law]
    assert od3.law.params == {"lam": 0.3}


def test_for_feature_gives_the_profile_as_that_feature_sees_it() -> None:
    profile = load_profile(SHAFT)
    od3 = profile.for_feature("od3")
    assert (od3.process.desired, od3.process.tolerance) == (30.0, 0.008)
    assert od3.law.name == "ewma" and od3.feature_names == ("od3",)
    assert od3.nc == profile.nc and od3.source == profile.source
    law = make_law(od3)
    assert law.name == "ewma" and law.settings.desired == 30.0 and law.params["lam"] == 0.3
    with pytest.raises(BadInput, match=r"no feature 'od4' in the profile \(features: od1, "
                                       r"od2, od3\)"):
        profile.for_feature("od4")


def test_missing_keys_of_a_feature_take_the_top_level_ones() -> None:
    profile = profile_from_dict({
        "process": {"tolerance": 0.01}, "axis": {"axis_per_dimension": -1.0},
        "law": {"name": "ptype", "e_lim": 0.002},
        "feature": [{"name": "bore", "desired": 12.0},
                    {"name": "face", "desired": 4.0, "tolerance": 0.02,
                     "axis_per_dimension": 0.25, "law": {"name": "nullband"}}]})
    bore, face = profile.features
    assert (bore.tolerance, bore.axis_per_dimension, bore.law.name) == (0.01, -1.0, "ptype")
    assert (face.tolerance, face.axis_per_dimension) == (0.02, 0.25)
    assert face.law == LawSettings(name="nullband")  # a table of its own: [law]'s defaults


def test_the_first_feature_is_the_default() -> None:
    profile = profile_from_dict({"feature": [{"name": "b", "desired": 2.0},
                                             {"name": "a", "desired": 1.0}]})
    assert profile.features[0].name == "b"


BAD = [
    ({"feature": [{"name": "o d", "desired": 20}]},
     "key 'feature[1].name': a feature name is letters, digits, '_' or '-', at most 32 "
     "characters (got 'o d')"),
    ({"feature": [{"name": "x" * 33, "desired": 20}]},
     f"key 'feature[1].name': a feature name is letters, digits, '_' or '-', at most 32 "
     f"characters (got '{'x' * 33}')"),
    ({"feature": [{"name": "od1"}]}, "key 'feature.od1.desired': Field required"),
    ({"feature": [{"name": "od1", "desired": -1}]},
     "key 'feature.od1.desired': Input should be greater than 0 (got -1)"),
    ({"feature": [{"name": "od1", "desired": 1}, {"name": "od1", "desired": 2}]},
     "key 'feature[2].name': 'od1' is the name of an earlier feature (each feature once)"),
    ({"feature": [{"name": "od1", "desired": 1, "tolerance": 0.002}]},
     "key 'feature.od1.law.e_lim': 0.003 must be smaller than the feature's tolerance (0.002)"),
    ({"feature": [{"name": "od1", "desired": 1, "law": {"name": "smtlc"}}]},
     "key 'feature.od1.law.name': unknown law 'smtlc' (known: none, smtilc, ptype, pdtype, "
     "ewma, dewma, nullband, robust)"),
    ({"feature": [{"name": "od1", "desired": 1, "law": {"params": {"rho": 5}}}]},
     "key 'feature.od1.law.params.rho': rho must satisfy 0 < rho < 2 (got 5.0)"),
    ({"feature": [{"name": "od1", "desired": 1, "law": {"c_max": -1}}]},
     "key 'feature.od1.law.c_max': Input should be greater than 0 (got -1)"),
    ({"feature": [{"name": "od1", "desired": 1, "colour": 2}]},
     "key 'feature.od1.colour': unknown key"),
    ({"feature": [{"name": "od1", "desired": 1, "axis_per_dimension": 0}]},
     "key 'feature.od1.axis_per_dimension': axis_per_dimension must not be 0 (X would never "
     "move) (got 0)"),
    ({"feature": [{"name": "od1", "desired": 1}], "nc": {"strategy": "work-shift"}},
     "key 'nc.strategy': work-shift shifts the whole program: features cannot have offsets "
     "of their own (use coordinates)"),
    ({"feature": [{"name": "od1", "desired": 1, "output": {"kind": "linuxcnc", "tool": 0}}]},
     "key 'feature.od1.output.tool': must be a whole number >= 1 (got 0)"),
    ({"feature": [{"name": "od1", "desired": 1, "output": {"kind": "lathe"}}]},
     "key 'feature.od1.output.kind': must be one of 'program', 'linuxcnc', 'offset-program' "
     "(got 'lathe')"),
    ({"feature": {"name": "od1"}},
     "key 'feature': write [[feature]] (one table per feature), not [feature] (got "
     "{'name': 'od1'})"),
]


@pytest.mark.parametrize(("data", "problem"), BAD)
def test_bad_feature_tables_are_one_line_naming_the_key_and_value(data, problem) -> None:
    with pytest.raises(BadInput) as refused:
        profile_from_dict(data, source="shaft.toml")
    assert refused.value.one_line() == f"shaft.toml: {problem}"


def test_a_bad_feature_in_a_file_is_exit_2_with_one_line(tmp_path: Path, cli) -> None:
    text = SHAFT.read_text().replace('name = "od3"', 'name = "od 3"')
    path = tmp_path / "shaft.toml"
    path.write_text(text)
    done = cli("profile", "show", path)
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr == (f"ncpost: {path}: key 'feature[3].name': a feature name is letters, "
                           "digits, '_' or '-', at most 32 characters (got 'od 3')\n")


def test_each_feature_has_its_output_the_program_by_default() -> None:
    from ncpost.outputs import LinuxCNCOutput, OutputKind, ProgramOutput

    profile = profile_from_dict({"feature": [
        {"name": "od", "desired": 20.0},
        {"name": "bore", "desired": 8.0, "output": {"kind": "linuxcnc", "tool": 3}}]})
    od, bore = profile.features
    assert od.output == ProgramOutput() and od.output.kind == OutputKind.PROGRAM
    assert bore.output == LinuxCNCOutput(tool=3)
    assert Profile().features[0].output == ProgramOutput()
    # a work shift refuses program outputs only: a tool-offset feature is no program section
    profile_from_dict({"nc": {"strategy": "work-shift"}, "feature": [
        {"name": "bore", "desired": 8.0, "output": {"kind": "linuxcnc", "tool": 3}}]})
