"""The paper's results reproduced, and the replay contract (section 4)."""

import csv
import io
import json

import pytest
from support.run import DATA

from ncpost.laws import Law, Settings, law_from_state, make_law
from ncpost.process_events import EventKind
from ncpost.profile import load_profile
from ncpost.sim.replay import COLUMNS, replay
from ncpost.sim.series import Series, load_series

PAPER_TABLE2_IN_TOLERANCE = 65
PAPER_TABLE2_MAX_ERROR_AFTER_FIRST = 0.007


def paper_law():
    return make_law(load_profile(), "smtilc")


def test_paper_step_recovers_from_part_16():
    """Section 4.1: a 0.01 mm step from part 15 on; every part from 16 on within +-e_lim."""
    result = replay(load_series(DATA / "paper_step.csv"), paper_law())
    after = [r for r in result.rows if r.part >= 16]
    assert after and all(abs(r.error) <= 0.003 for r in after)
    assert result.rows[14].part == 15 and abs(result.rows[14].error) > 0.003


def test_paper_impulse_recovers_from_part_18():
    """Section 4.1: a 0.01 mm impulse on part 15 only; every part from 18 on within +-e_lim."""
    result = replay(load_series(DATA / "paper_impulse.csv"), paper_law())
    assert all(abs(r.error) <= 0.003 for r in result.rows if r.part >= 18)
    # the law reacts to the impulse and then has to undo it: part 16 overshoots
    assert result.rows[15].error > 0.003


def test_table2_replay_figures(capsys):
    """Table 2 baseline replayed with the paper's law and parameters.

    The paper's with-compensation column is a second physical run, not a replay of the baseline,
    so the figures differ; both are printed and the README shows them side by side.
    """
    result = replay(load_series(DATA / "table2_baseline.csv"), paper_law())
    s = result.summary()
    with capsys.disabled():
        print(f"\nTable 2 replay: {s['in_tolerance']}/68 in tolerance, max error after first "
              f"{s['max_abs_error_after_first']} mm (paper's run: {PAPER_TABLE2_IN_TOLERANCE}/68, "
              f"{PAPER_TABLE2_MAX_ERROR_AFTER_FIRST} mm)")
    assert s["parts"] == 68
    assert s["in_tolerance"] == 61
    assert s["in_tolerance_after_first"] == 61
    assert s["max_abs_error"] == 0.013
    assert s["max_abs_error_after_first"] == 0.0086
    # The paper prints 33 of 68 for its baseline column, but its own data give 29 with the
    # strict count it uses for the compensated column (65) and 34 with <=; we count strictly.
    none = replay(load_series(DATA / "table2_baseline.csv"), make_law(load_profile(), "none"))
    assert none.summary()["in_tolerance"] == 29
    assert none.summary()["max_abs_error"] == 0.019


def test_first_part_change_is_limited_to_c_max():
    """Part 1 of Table 2 is 13 um small; Eq. 27 asks for more than c_max = 0.01."""
    result = replay(load_series(DATA / "table2_baseline.csv"), paper_law())
    assert result.rows[0].action == "limit"
    assert result.rows[1].compensation == 0.01
    assert str(result.rows[1].dimension) == "9.434"


def test_gain_scales_the_effect_of_compensation():
    series = Series((1, 2, 3), (9.445, 9.445, 9.445), (0.0, 0.0, 0.0))
    half = replay(series, make_law(load_profile(), "ptype"), gain=0.5)
    # ptype L=0.7: com_2 = 0.7 * -0.010 = -0.007 -> quantised to X steps of 0.0002 mm
    assert half.rows[1].compensation == -0.007
    assert str(half.rows[1].dimension) == "9.4415"


def test_queue_delays_the_compensation():
    series = Series((1, 2, 3, 4), (9.445,) * 4, (0.0,) * 4)
    result = replay(series, make_law(load_profile(), "ptype"), queue=1)
    assert [r.compensation for r in result.rows] == [0.0, 0.0, -0.007, -0.007]


def test_gauge_error_is_measured_but_not_real():
    series = Series((1, 2), (9.435, 9.435), (0.02, 0.0))
    result = replay(series, make_law(load_profile(), "ptype"))
    assert str(result.rows[0].measured) == "9.455"
    assert str(result.rows[0].dimension) == "9.435"
    assert result.rows[0].in_tolerance
    # P-type believed the gauge: 0.7 * -0.020, limited to c_max
    assert result.rows[0].action == "limit" and result.rows[1].compensation == -0.01


def test_state_restore_mid_series_changes_nothing():
    series = load_series(DATA / "table2_baseline.csv")
    whole = replay(series, paper_law())
    law = paper_law()
    first = replay(series.head(30), law)
    restored = law_from_state(json.loads(json.dumps(law.state())))
    rest = Series(series.parts[30:], series.dimension[30:], series.gauge_error[30:])
    assert first.rows == whole.rows[:30]
    # the tail starts from the compensation the law planned after part 30
    second = replay(rest, restored, initial=restored.current)
    assert second.rows == whole.rows[30:]


def test_cli_json_summary_has_contract_shape(cli):
    proc = cli("replay", DATA / "table2_baseline.csv", "--law", "smtilc", "--json")
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    assert list(summary) == [
        "law", "parts", "in_tolerance", "in_tolerance_after_first", "max_abs_error",
        "max_abs_error_after_first", "rms_error", "params",
    ]
    assert summary["law"] == "smtilc" and summary["parts"] == 68
    assert summary["params"]["alpha"] == 10.0 and summary["params"]["mu"] == 0.5


def test_cli_csv_columns_and_output_file(tmp_path, cli):
    out = tmp_path / "run.csv"
    proc = cli("replay", DATA / "paper_step.csv", "--param", "alpha=20", "-o", out)
    assert proc.returncode == 0, proc.stderr
    rows = list(csv.DictReader(io.StringIO(out.read_text())))
    assert tuple(rows[0]) == COLUMNS
    assert rows[14]["action"] == "compensate" and rows[14]["in_tolerance"] == "false"
    assert {r["action"] for r in rows} <= {"hold", "compensate", "limit", "remeasure", "alarm"}


@pytest.mark.parametrize(
    ("content", "expected"),
    [
        ("part,size\n1,9.4\n", "x.csv:1: missing column 'dimension'"),
        ("part,dimension\n1,9.4\n2,abc\n", "x.csv:3: column 'dimension': 'abc' is not a number"),
        ("part,dimension\n1,nan\n", "x.csv:2: column 'dimension': 'nan' is not a finite number"),
        ("part,dimension\n1,inf\n", "x.csv:2: column 'dimension': 'inf' is not a finite number"),
        ("part,dimension\n1,9.4\n1,9.4\n", "x.csv:3: duplicate part number 1"),
        ("part,dimension\n2,9.4\n1,9.4\n", "x.csv:3: non-increasing part number 1"),
        ("", "x.csv: empty file"),
        ("part,dimension\n", "x.csv: no data rows"),
        ("part,dimension\n0,9.4\n", "x.csv:2: column 'part': '0' is not a positive whole number"),
        ("part,dimension,event\n1,9.4,\n2,9.4,dressing\n",
         "x.csv:3: column 'event': 'dressing' is not an event (known: dress, wheel_change, "
         "restart, new_batch)"),
        ("part,dimension,noise_free\n1,9.4,x\n", "x.csv:2: column 'noise_free': 'x' is not a"),
        ("part,dimension,dimension\n1,9.4,9.5\n",
         "x.csv:1: column 'dimension' appears twice"),
        ("part,dimension,gauge_eror\n1,9.4,0.01\n", "x.csv:1: unknown column 'gauge_eror'"),
        ("part,dimension\n1,9.4\n2,\"9.41\n", "x.csv:3: not valid CSV: unexpected end"),
        ("part,dimension\n1,9.4\n2,\"9.4\"1\n", "x.csv:3: not valid CSV: ',' expected"),
    ],
)
def test_bad_series_exit_2_with_one_line(tmp_path, content, expected, cli):
    bad = tmp_path / "x.csv"
    bad.write_text(content)
    proc = cli("replay", "x.csv", "-o", "out.csv", cwd=tmp_path)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"ncpost: {expected}"), proc.stderr
    assert not (tmp_path / "out.csv").exists()
    assert [p.name for p in tmp_path.iterdir()] == ["x.csv"]


@pytest.mark.parametrize(
    ("content", "where"),
    [(b"part,dimension\n1,9.4\xb5\n", "2: not UTF-8 text: byte 0xb5"),   # latin-1 micro sign
     (b"\xff\xfep\x00a\x00r\x00t\x00\n\x00", "1: not UTF-8 text: byte 0xff"),  # UTF-16
     (b"part,dimension\n1,9.4\n\n2,9.4\n3,\xe9\n", "5: not UTF-8 text: byte 0xe9")],
)
def test_series_not_utf8_is_exit_2_naming_line_and_byte(tmp_path, content, where, cli):
    (tmp_path / "x.csv").write_bytes(content)
    proc = cli("replay", "x.csv", "--json", cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().splitlines() == [f"ncpost: x.csv:{where}"], proc.stderr


def test_series_with_a_spreadsheets_byte_order_mark_reads_as_without(tmp_path, cli):
    text = (DATA / "paper_step.csv").read_text()
    (tmp_path / "bom.csv").write_bytes(b"\xef\xbb\xbf" + text.encode())
    with_bom = cli("replay", "bom.csv", "--json", cwd=tmp_path)
    without = cli("replay", DATA / "paper_step.csv", "--json")
    assert with_bom.returncode == 0, with_bom.stderr
    assert with_bom.stdout == without.stdout


@pytest.mark.parametrize(
    ("toml", "expected"),
    [
        ("[law]\nnmae = 'smtilc'\n", "bad.toml: key 'law.nmae': unknown key"),
        ("[law]\ne_lim = 0.006\n", "bad.toml: key 'law.e_lim': 0.006 must be smaller than"),
        ("[law]\nc_max = -0.01\n", "bad.toml: key 'law.c_max': Input should be greater than 0"),
        ("[process]\ntolerance = 'x'\n", "bad.toml: key 'process.tolerance': Input should be"),
        ("[law\n", "bad.toml:1: not valid TOML"),
        ("[law]\nname = 'pid'\n", "bad.toml: key 'law.name': unknown law 'pid' (known: none, "),
        ("[law.params]\nalpha = -1\n",
         "bad.toml: key 'law.params.alpha': alpha must satisfy alpha > 0 (got -1.0)"),
    ],
)
def test_bad_profile_exit_2_naming_the_key(tmp_path, toml, expected, cli):
    (tmp_path / "bad.toml").write_text(toml)
    proc = cli("replay", DATA / "paper_step.csv", "--profile", "bad.toml", cwd=tmp_path)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and expected in lines[0], proc.stderr


def test_unknown_param_names_the_law_and_param(cli):
    proc = cli("replay", DATA / "paper_step.csv", "--param", "gamma=1")
    assert proc.returncode == 2
    assert "law 'smtilc' has no parameter 'gamma'" in proc.stderr


class Recording(Law):
    """Moves by one X step (0.2 um) per measured part and by ten at an event, so where each
    lands in the replay shows in the compensation the parts were ground with."""

    name = "recording_test_law"

    def reset_state(self) -> None:
        self.told: list[tuple[str, int | None, int]] = []

    def _in_dead_band(self, error) -> bool:
        return False

    def _propose(self, measured, error, applied):
        return self.current + 0.0002, "step"

    def _on_event(self, kind, part):
        self.told.append((kind.value, part, self.parts_seen))
        return self.current + 0.002, "event"


@pytest.mark.parametrize("queue", [0, 1, 2])
def test_an_event_is_told_before_its_part_is_ground(queue):
    """The event before part 5 comes after the law set part 5's program (from part 4 - queue),
    before the parts still queued are measured, and changes part 5's program."""
    n = 8
    series = Series(tuple(range(1, n + 1)), (9.435,) * n, (0.0,) * n,
                    events=tuple(EventKind.DRESS if k == 4 else None for k in range(n)))
    settings = Settings(c_max=0.01)
    law = Recording(settings)
    rows = replay(series, law, queue=queue).rows
    assert law.told == [("dress", 5, 4 - queue)]
    steps = [round(float(r.compensation) / 0.0002) for r in rows]
    before = [0] * (queue + 1) + list(range(1, n - queue))
    assert steps == [s + (10 if k >= 4 else 0) for k, s in enumerate(before)]
    assert replay(series, Recording(settings), queue=queue, events=False).rows != rows


@pytest.mark.parametrize("name", ["none", "smtilc", "ptype", "pdtype", "ewma", "dewma",
                                  "nullband"])
def test_the_peers_ignore_events(name):
    series = load_series(DATA / "table2_baseline.csv")
    kinds = list(EventKind)
    eventful = Series(series.parts, series.dimension, series.gauge_error,
                      events=tuple(kinds[k % 4] if k % 7 == 3 else None
                                   for k in range(len(series))))
    told = replay(eventful, make_law(load_profile(), name))
    assert told.rows == replay(series, make_law(load_profile(), name)).rows


def test_cli_tells_the_law_the_events_unless_asked_not_to(cli):
    wear = DATA / "scenarios" / "wheel_wear.csv"
    told = cli("replay", wear, "--law", "robust", "--json")
    plain = cli("replay", wear, "--law", "robust", "--json", "--no-events")
    assert told.returncode == plain.returncode == 0, told.stderr + plain.stderr
    assert json.loads(told.stdout)["in_tolerance_after_first"] == 118  # dressings 71, 106 good
    assert json.loads(plain.stdout)["in_tolerance_after_first"] == 117


@pytest.mark.parametrize(("key", "value"), [("e_lim", "0.001"), ("c_max", "0.002"),
                                            ("com_limit", "0.004")])
def test_param_sets_the_law_settings_as_the_profile_would(tmp_path, key, value, cli):
    """`--param e_lim=...` (and c_max, com_limit): the names the laws document, as in
    `[law]`; the replay is the one of a profile with that value."""
    (tmp_path / "p.toml").write_text(f"[law]\n{key} = {value}\n")
    by_param = cli("replay", DATA / "paper_step.csv", "--param", f"{key}={value}", "--json")
    by_profile = cli("replay", DATA / "paper_step.csv", "-p", tmp_path / "p.toml", "--json")
    default = cli("replay", DATA / "paper_step.csv", "--json")
    assert by_param.returncode == 0, by_param.stderr
    assert by_param.stdout == by_profile.stdout != default.stdout


@pytest.mark.parametrize(("param", "expected"), [
    ("e_lim=0.005", "key 'e_lim': 0.005 must be smaller than process.tolerance (0.005)"),
    ("e_lim=-1", "key 'e_lim': Input should be greater than or equal to 0 (got -1.0)"),
    ("c_max=0", "key 'c_max': Input should be greater than 0 (got 0.0)"),
    ("com_limit=inf", "key 'com_limit': Input should be a finite number (got inf)"),
])
def test_bad_law_setting_param_is_exit_2_naming_it(param, expected, cli):
    proc = cli("replay", DATA / "paper_step.csv", "--param", param, "--json")
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [f"ncpost: <input>: {expected}"]


@pytest.mark.parametrize("gain", ["nan", "inf", "-inf", "0"])
def test_replay_gain_not_finite_or_zero_is_exit_2_naming_it(gain, cli):
    """As bench's --gain: a nan gain was reported as 'measured value nan' with no key."""
    proc = cli("replay", DATA / "paper_step.csv", "--gain", gain, "--json")
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        f"ncpost: <input>: key '--gain': --gain must be a finite number other than 0 "
        f"(got {float(gain)!r})"]
