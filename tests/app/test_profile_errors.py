"""Every profile key's error names the file, the key and the bad value, in one line, exit 2:
generated over the profile's own declaration (every key of every section, of a [[feature]]
table and of its law), each with the bad values of its type, written to a real file."""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path
from typing import Any

import pytest
from support.run import run_ncpost

from ncpost.errors import BadInput
from ncpost.profile import PROFILE_DIR, Profile, load_profile
from ncpost.sim.demo import dump_toml

SECRETS = ("mqtt.password",)  # the message must never show it


def leaves(table: dict[str, Any], prefix: tuple[str, ...] = ()):
    for key, value in table.items():
        if isinstance(value, dict) and value and key != "params":
            yield from leaves(value, (*prefix, key))
        else:
            yield (*prefix, key), value


def bad_values(default: Any) -> list[Any]:
    """Values of the wrong type or out of every range a key of this default's type has."""
    if isinstance(default, bool):
        return ["maybe", 2]
    if isinstance(default, int):
        return ["abc", -7, 2.5, 10**9]
    if isinstance(default, float):
        return ["abc", -7.5, True]
    if isinstance(default, str | None):
        return [12345, "no-such-value-x", ["a"]]
    if isinstance(default, list):
        return [["bogus-x"], 7, [1.5]]
    return [7]


def cases() -> list[tuple[str, Any, dict[str, Any]]]:
    """(dotted key, bad value, the file's data) for every key the profile declares."""
    found = []
    defaults = Profile().model_dump(mode="json")
    defaults["law"]["params"] = {"rho": 1.0, "mu": 0.5}  # the default law's own
    defaults.pop("feature")
    for path, default in leaves(defaults):
        for value in bad_values(default):
            data: dict[str, Any] = {"mqtt": {"machine": "g1"}} if path[0] == "mqtt" else {}
            table = data
            for key in path[:-1]:
                table = table.setdefault(key, {})
            table[path[-1]] = value
            found.append((".".join(path), value, data))
    shaft = tomllib.loads((PROFILE_DIR / "stepped_shaft_fanuc.toml").read_text())
    od3 = Profile.model_validate(shaft).model_dump(mode="json")["feature"][2]
    od3["law"]["params"] = {"lam": 0.3}
    for path, default in leaves({k: v for k, v in od3.items() if k != "name"}):
        for value in bad_values(default):
            data = copy.deepcopy(shaft)
            table = data["feature"][2]
            for key in path[:-1]:
                table = table.setdefault(key, {})
            table[path[-1]] = value
            found.append((".".join(("feature", "od3", *path)), value, data))
    return found


CASES = cases()


@pytest.mark.parametrize(("key", "value", "data"), CASES,
                         ids=[f"{k}={v!r}" for k, v, _ in CASES])
def test_every_profile_error_names_the_file_the_key_and_the_value(tmp_path: Path, key: str,
                                                                  value: Any, data: dict) -> None:
    path = tmp_path / "shop.toml"
    path.write_text(dump_toml(data))
    try:
        load_profile(path)
    except BadInput as exc:
        line = exc.one_line()
    else:
        return  # a value of this key's type that is fine here (a name, a path)
    assert "\n" not in line
    assert line.startswith(f"{path}: key '{key}"), line
    if key in SECRETS:
        assert str(value) not in line.split(": ", 2)[-1] or str(value) in key
        return
    quoted = [repr(value)] + ([repr(v) for v in value] if isinstance(value, list) else [])
    assert any(q in line for q in quoted), line


def test_most_bad_values_are_refused_at_load() -> None:
    """The generator is not vacuous: the profile refuses the bad values of nearly every key."""
    refused = 0
    for _, _, data in CASES:
        try:
            Profile.model_validate(data)
        except ValueError:
            refused += 1
    assert refused >= 0.75 * len(CASES) > 150


@pytest.mark.slow
def test_hold_on_with_a_bad_kind_exits_2_quoting_it(tmp_path: Path) -> None:
    path = tmp_path / "shop.toml"
    path.write_text('[service]\nhold_on = ["out_of_tolerance", "wheel_on_fire"]\n')
    done = run_ncpost("profile", "show", path)
    assert done.returncode == 2
    assert done.stderr.startswith(f"ncpost: {path}: key 'service.hold_on.1': Input should be")
    assert done.stderr.rstrip().endswith("(got 'wheel_on_fire')")
    assert done.stderr.count("\n") == 1


def _replaced(data: Any, old: float, new: float) -> Any:
    if isinstance(data, dict):
        return {k: _replaced(v, old, new) for k, v in data.items()}
    if isinstance(data, list):
        return [_replaced(v, old, new) for v in data]
    return new if data == old and type(data) is float else data


def float_cases() -> list[tuple[str, float, dict[str, Any]]]:
    """(dotted key, inf or nan, the file's data) for every float key (those bad_values gives
    -7.5) and a law parameter: TOML has `inf` and `nan`, none of which is a size, a limit or a
    factor."""
    floats = [(key, data) for key, value, data in CASES if value == -7.5]
    floats.append(("law.params.rho", {"law": {"params": {"rho": -7.5}}}))
    return [(key, value, _replaced(data, -7.5, value)) for key, data in floats
            for value in (float("inf"), float("-inf"), float("nan"))]


FLOAT_CASES = float_cases()


@pytest.mark.parametrize(("key", "value", "data"), FLOAT_CASES,
                         ids=[f"{k}={v!r}" for k, v, _ in FLOAT_CASES])
def test_no_float_key_takes_inf_or_nan(tmp_path: Path, key: str, value: float,
                                       data: dict) -> None:
    path = tmp_path / "shop.toml"
    path.write_text(dump_toml(data))
    with pytest.raises(BadInput) as caught:
        load_profile(path)
    line = caught.value.one_line()
    assert line.startswith(f"{path}: key '{key}'") and f"(got {value!r})" in line, line


def test_the_float_cases_cover_the_limits_and_factors() -> None:
    keys = {key for key, _, _ in FLOAT_CASES}
    assert {"process.desired", "process.tolerance", "law.c_max", "law.com_limit", "law.e_lim",
            "axis.axis_per_dimension", "axis.resolution", "law.params.rho",
            "feature.od3.desired", "feature.od3.law.c_max"} <= keys, sorted(keys)
