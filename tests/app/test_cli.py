"""The command line as a whole: -h and --version everywhere, rewrite's offset limit, text from
records and files escaped on the terminal, `ncpost profile`, the demo's input checks."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
import tomllib
from decimal import Decimal
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from support.run import ROOT, processes_naming, run_ncpost

from ncpost.cli import checked_offset, command_tree, offset_limit, package_version, run
from ncpost.errors import BadInput
from ncpost.loop.store import NewAlarm, Store
from ncpost.profile import PROFILE_DIR, load_profile, profile_from_dict
from ncpost.terminal import printable

SHIPPED = sorted(p.stem for p in PROFILE_DIR.glob("*.toml"))
SINGLE = [name for name in SHIPPED if not load_profile(name).has_features]
FANUC = ROOT / "sample_programs" / "insert_35deg_fanuc.nc"


def invoke(*args: object, capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    """The command line in-process (what `ncpost` runs, without a Python start-up)."""
    code = run([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def every_command() -> list[tuple[str, ...]]:
    paths, pending = [], [((), command_tree())]
    while pending:
        path, command = pending.pop()
        paths.append(path)
        for name, sub in getattr(command, "commands", {}).items():
            pending.append(((*path, name), sub))
    return sorted(paths)


COMMANDS = every_command()


def test_the_command_tree_has_every_command() -> None:
    names = {" ".join(p) for p in COMMANDS}
    assert {"", "rewrite", "replay", "serve", "history", "alarm list", "alarm ack", "resume",
            "gauge emulate", "gauge listen", "bench", "demo", "report", "profile list",
            "profile show", "profile init"} <= names


@pytest.mark.parametrize("path", COMMANDS, ids=lambda p: " ".join(p) or "ncpost")
def test_every_command_has_h_and_version(path: tuple[str, ...], capsys) -> None:
    code, out, _ = invoke(*path, "-h", capsys=capsys)
    assert code == 0 and f"Usage: ncpost {' '.join(path)}".rstrip() in out
    assert re.search(r"--help\s+-h\s", out) and "--version" in out
    code, out, _ = invoke(*path, "--version", capsys=capsys)
    assert (code, out) == (0, f"ncpost {package_version()}\n")


@pytest.mark.slow
def test_version_and_h_from_the_installed_entry_point() -> None:
    done = run_ncpost("--version")
    assert (done.returncode, done.stdout) == (0, f"ncpost {package_version()}\n")
    assert package_version() == tomllib.loads(
        (ROOT / "pyproject.toml").read_text())["project"]["version"]
    done = run_ncpost("rewrite", "-h")
    assert done.returncode == 0 and "--max-offset" in done.stdout


# --- rewrite: the offset limit ------------------------------------------------------------------
def profile_with(com_limit: float, axis: float, resolution: float) -> object:
    return profile_from_dict({"law": {"com_limit": com_limit},
                              "axis": {"axis_per_dimension": axis, "resolution": resolution}})


offsets = st.decimals(min_value=Decimal("-1e12"), max_value=Decimal("1e12"), places=6,
                      allow_nan=False, allow_infinity=False)
profiles = st.builds(
    profile_with,
    com_limit=st.sampled_from([0.001, 0.02, 0.05, 0.3, 2.0]),
    axis=st.sampled_from([0.5, -0.5, 1.0, -1.0, 2.0, 0.25]),
    resolution=st.sampled_from([0.0001, 0.001, 0.00005, 0.01]))


@settings(max_examples=100, deadline=None)
@given(raw=offsets, profile=profiles)
def test_an_offset_is_written_only_within_the_profile_limit(raw: Decimal, profile) -> None:
    limit = Decimal(repr(profile.law.com_limit)) * abs(Decimal(repr(
        profile.axis.axis_per_dimension)))
    resolution = Decimal(repr(profile.axis.resolution))
    exact_steps = (raw / resolution).to_integral_value()  # half to even, as the rewriter
    expected = exact_steps * resolution
    if abs(expected) > limit:
        with pytest.raises(BadInput) as refused:
            checked_offset(raw, profile)
        line = refused.value.one_line()
        assert f"{raw} mm is beyond the limit of {limit.normalize()} mm" in line
        assert "law.com_limit" in line and "\n" not in line
    else:
        rounded, note = checked_offset(raw, profile)
        assert rounded == expected and abs(rounded) <= limit
        assert (note is not None) == (rounded == 0 and raw != 0)


@settings(max_examples=100, deadline=None)
@given(raw=offsets, cap=st.decimals(min_value=0, max_value=100, places=4))
def test_max_offset_replaces_the_profile_limit(raw: Decimal, cap: Decimal) -> None:
    profile = load_profile(None)
    assert offset_limit(profile, cap) == (cap, "--max-offset")
    rounded = (raw / Decimal("0.0001")).to_integral_value() * Decimal("0.0001")
    if abs(rounded) > cap:
        with pytest.raises(BadInput, match=r"--max-offset\); give --max-offset"):
            checked_offset(raw, profile, cap)
    else:
        assert checked_offset(raw, profile, cap)[0] == rounded


@pytest.mark.parametrize("profile", SINGLE)  # with features: tests/gcode/test_rewrite_features.py
@pytest.mark.parametrize("offset", ["4", "1000", "1e9", "-0.0252", "1e999999"])
def test_rewrite_refuses_an_offset_beyond_the_limit(profile: str, offset: str, tmp_path: Path,
                                                    capsys) -> None:
    out = tmp_path / "out.nc"
    prof = load_profile(profile)
    master = Path(prof.source).parent / prof.nc.master
    code, stdout, stderr = invoke("rewrite", master, f"--offset={offset}", "--profile", profile,
                                  "-o", out, capsys=capsys)
    assert code == 2 and stdout == ""
    [line] = stderr.splitlines()
    assert f"{Decimal(offset)} mm is beyond the limit of 0.025 mm (law.com_limit 0.05 x " \
           "|axis.axis_per_dimension| 0.5 in " in line and profile in line
    assert not out.exists()


def test_rewrite_beyond_the_limit_with_max_offset(capsys) -> None:
    code, out, _ = invoke("rewrite", FANUC, "--offset", "4", "--max-offset", "5", capsys=capsys)
    assert code == 0 and "\nN70 G0 X24.0 C0.\n" in out  # the master's X20.0
    code, _, err = invoke("rewrite", FANUC, "--offset", "4", "--max-offset", "3", capsys=capsys)
    assert code == 2 and "beyond the limit of 3 mm (--max-offset)" in err
    code, _, err = invoke("rewrite", FANUC, "--offset", "0.001", "--max-offset", "-1",
                          capsys=capsys)
    assert code == 2 and "--max-offset -1 must be >= 0" in err


def test_an_offset_that_rounds_to_zero_says_so_and_writes_the_master(tmp_path: Path,
                                                                     capsys) -> None:
    out = tmp_path / "out.nc"
    code, _, err = invoke("rewrite", FANUC, "--offset", "0.00004", "-o", out, capsys=capsys)
    assert code == 0
    assert err == ("ncpost: note: --offset 0.00004 rounds to 0 at axis.resolution "
                           "0.0001 mm: the program is written with its X values unchanged\n")
    assert out.read_bytes() == FANUC.read_bytes()
    code, _, err = invoke("rewrite", FANUC, "--offset", "0", "-o", out, capsys=capsys)
    assert code == 0 and err == ""  # asked for 0: no note


# --- text from records and files on the terminal ------------------------------------------------
HOSTILE = ["two\nlines", "ESC \x1b[2J\x1b]0;title\x07", "cr\rover", "bidi \u202e", "nul\x00",
           "del\x7f", "c1 \x9b31m", "sep\u2028", "bad byte \udcff", "tab\tx"]
STORABLE = [t for t in HOSTILE if "\udcff" not in t]  # SQLite text is UTF-8


@pytest.mark.parametrize("text", HOSTILE)
def test_printable_leaves_no_control_character(text: str) -> None:
    shown = printable(text)
    assert shown.isprintable() and len(shown.splitlines()) == 1
    assert printable("plain text, é, µm, ±0.005") == "plain text, é, µm, ±0.005"
    assert printable("a\nb\x1b") == "a\\nb\\x1b" and printable("\udcff\u202e") == "\\xff\\u202e"


def fill_store(folder: Path, texts: list[str]) -> None:
    from decimal import Decimal as D

    from ncpost.loop.store import NewDecision, Reading

    with Store(folder) as store:
        for part, text in enumerate(texts, start=1):
            with store.transaction():
                rid = store.add_reading(Reading(f"r{part}.json", f"sha{part}", part, D("9.43"),
                                                "applied", unit="mm", gauge=text,
                                                measured_at="2026-12-14T10:31:02.120Z", raw=text))
                store.add_decision(rid, NewDecision(
                    part=part, final=True, measured=9.43, error=0.005, applied=0.0,
                    compensation_next=0.0, offset_next=D("0"), action="hold", reason=text,
                    law_state={"law": "none"}, in_force=0.0, oot_run=0, drop_status="pending"))
                store.add_alarm(NewAlarm("bad_record", f"message {text}", part, stops=True))


def test_history_and_alarms_escape_what_the_records_hold(tmp_path: Path, capsys) -> None:
    fill_store(tmp_path, STORABLE)
    rows = len(STORABLE)
    for args in (["history"], ["alarm", "list"], ["alarm", "list", "--all"]):
        code, out, _ = invoke(*args, "--state", str(tmp_path), capsys=capsys)
        assert code == 0 and all(line.isprintable() for line in out.splitlines())
        assert len(out.splitlines()) == 1 + rows  # the header and one line per row, no more
        assert "\x1b" not in out and "\\x1b[2J" in out and "two\\nlines" in out
    code, out, _ = invoke("alarm", "ack", "--all", "--state", str(tmp_path), capsys=capsys)
    assert code == 0 and "\x1b" not in out and len(out.splitlines()) == rows + 1
    code, out, _ = invoke("resume", "--state", str(tmp_path), capsys=capsys)
    assert code == 0 and "\x1b" not in out and len(out.splitlines()) == rows
    # --json keeps the text exactly (JSON escapes it)
    code, out, _ = invoke("history", "--json", "--state", str(tmp_path), capsys=capsys)
    assert [r["reason"] for r in json.loads(out)] == STORABLE and "\x1b" not in out


def test_bench_shows_scenario_file_names_escaped_and_without_markup(tmp_path: Path,
                                                                   capsys) -> None:
    name = "chip\x1b[31m [bold]x[red]"
    (tmp_path / f"{name}.csv").write_text("part,dimension\n1,9.43\n2,9.44\n3,9.433\n")
    code, out, _ = invoke("bench", "--scenarios", tmp_path, capsys=capsys)
    assert code == 0 and "\x1b" not in out
    assert "chip\\x1b[31m [bold]x[red]" in out  # as the file is named, not bold
    code, out, _ = invoke("bench", "--scenarios", tmp_path, "--json", capsys=capsys)
    assert list(json.loads(out)["scenarios"]) == [name]


@pytest.mark.parametrize("text", HOSTILE)
def test_bad_input_messages_escape_the_value_they_quote(text: str) -> None:
    line = BadInput(f"unexpected character {text!s}", source=f"in{text}.nc", line=3).one_line()
    assert line.isprintable() and "\x1b" not in line


def test_a_profile_value_with_escapes_is_quoted_on_one_safe_line(tmp_path: Path,
                                                                 capsys) -> None:
    bad = tmp_path / "bad\x1b[31m.toml"
    bad.write_text('[nc]\ndialect = "fanuc\\u001b[2J\\nX"\n', encoding="utf-8")
    code, _, err = invoke("rewrite", FANUC, "--offset", "0.001", "--profile", bad, capsys=capsys)
    assert code == 2 and "\x1b" not in err
    assert len(err.splitlines()) == 1 and "bad\\x1b[31m.toml" in err


# --- ncpost profile -----------------------------------------------------------------------------
def test_profile_list_names_every_shipped_profile(capsys) -> None:
    code, out, _ = invoke("profile", "list", capsys=capsys)
    lines = out.splitlines()
    assert code == 0 and lines[0].split() == ["name", "dialect", "law", "summary"]
    assert [line.split()[0] for line in lines[1:]] == SHIPPED
    assert re.search(r"^paper_insert_grinder\s+fanuc\s+smtilc\s+The paper's case$", out, re.M)


@pytest.mark.parametrize("name", SHIPPED)
def test_profile_show_prints_the_shipped_file(name: str, capsys) -> None:
    code, out, _ = invoke("profile", "show", name, capsys=capsys)
    assert code == 0 and out == (PROFILE_DIR / f"{name}.toml").read_text()


@pytest.mark.parametrize("name", SHIPPED)
def test_profile_init_copies_profile_and_master_to_edit(name: str, tmp_path: Path,
                                                        capsys) -> None:
    folder = tmp_path / "shop" / "grinder 1"
    code, out, _ = invoke("profile", "init", name, str(folder), capsys=capsys)
    shipped = load_profile(name)
    master = Path(shipped.source).parent / shipped.nc.master
    assert code == 0 and out.splitlines() == [f"wrote {folder / (name + '.toml')}",
                                               f"wrote {folder / master.name}"]
    copy = load_profile(folder / f"{name}.toml")
    assert copy.nc.master == master.name  # beside the copy, and the same bytes
    assert (folder / master.name).read_bytes() == master.read_bytes()
    # the same profile but for the master's path; the comments stay for the user
    assert copy.model_dump() == shipped.model_copy(
        update={"nc": shipped.nc.model_copy(update={"master": master.name})}).model_dump()
    text = (folder / f"{name}.toml").read_text()
    assert text.count("\n") == (PROFILE_DIR / f"{name}.toml").read_text().count("\n")
    # a second init refuses and changes nothing
    code, _, err = invoke("profile", "init", name, str(folder), capsys=capsys)
    assert code == 2 and "exists already; not overwritten" in err
    assert (folder / f"{name}.toml").read_text() == text


def test_profile_commands_refuse_unknown_names(tmp_path: Path, capsys) -> None:
    for args in (["profile", "show", "no_such"], ["profile", "init", "no_such", tmp_path]):
        code, _, err = invoke(*args, capsys=capsys)
        assert code == 2
        assert err.strip() == ("ncpost: no_such: no such profile file or shipped "
                                       f"profile (shipped: {', '.join(SHIPPED)})")
    assert list(tmp_path.iterdir()) == []


# --- demo: inputs checked before anything runs --------------------------------------------------
@pytest.mark.parametrize(("args", "message"), [
    (["--law", "foo"], "key '--law': unknown law 'foo' (known: none, smtilc,"),
    (["--chart", "/nonexistent/x.png"], "/nonexistent/x.png: key '--chart': no such folder"),
    (["--chart", "chart.txt"], "chart.txt: key '--chart': the chart must end in .png or .html"),
    (["--chart", "."], "key '--chart': the chart must end in .png or .html"),
    (["--scenario", "nope"], "key '--scenario': unknown scenario 'nope'"),
    (["--parts", "0"], "--parts must be >= 1"),
    (["--speed", "0"], "--speed must be a number > 0"),
    (["--speed", "nan"], "--speed must be a number > 0"),
    (["--noise", "-1"], "--noise must be a number >= 0"),
])
def test_demo_refuses_bad_input_at_once_and_leaves_no_folder(args: list[str], message: str,
                                                             tmp_path: Path, monkeypatch,
                                                             capsys) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # where a demo folder would go
    code, _, err = invoke("demo", *args, capsys=capsys)
    assert code == 2 and message in err, err
    assert len(err.splitlines()) == 1
    assert list(tmp_path.iterdir()) == []  # no demo folder, no chart


@pytest.mark.slow
def test_demo_with_an_unknown_law_fails_at_once(tmp_path: Path) -> None:
    started = time.monotonic()
    done = run_ncpost("demo", "--law", "foo", cwd=tmp_path, timeout=20,
                      env={**os.environ, "TMPDIR": str(tmp_path)})
    assert done.returncode == 2 and time.monotonic() - started < 10  # it waited 30 s before
    assert done.stderr.startswith("ncpost: <input>: key '--law': unknown law 'foo'")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
@pytest.mark.parametrize("how", ["sigterm", "service_dies"])
def test_a_demo_that_stops_halfway_leaves_no_folder_and_no_service(how: str,
                                                                   tmp_path: Path) -> None:
    env = {**os.environ, "TMPDIR": str(tmp_path)}
    demo = subprocess.Popen([sys.executable, "-m", "ncpost", "demo", "--parts", "400",
                             "--chart", str(tmp_path / "chart.png")], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        # The ready line: printed once the demo's SIGTERM handler is in place (a signal before
        # it ends the demo by the default action, -15, with its folders left behind)
        assert demo.stdout is not None
        ready = demo.stdout.readline()
        assert ready.startswith("demo folders: "), ready + demo.stderr.read()
        [folder] = tmp_path.glob("ncpost-demo-*")  # the line may wrap a long path
        # a part in: the service runs and has decided one (its program in the job folder)
        deadline = time.monotonic() + 60
        while not list(folder.glob("jobs/*.nc")):
            assert time.monotonic() < deadline and demo.poll() is None
            time.sleep(0.01)
        if how == "sigterm":
            demo.send_signal(signal.SIGTERM)
        else:
            [serve] = processes_naming(folder)
            os.kill(serve, signal.SIGKILL)
        out, err = demo.communicate(timeout=60)
    finally:
        if demo.poll() is None:
            demo.kill()
    if how == "sigterm":
        assert demo.returncode == 143
    else:
        assert demo.returncode == 1 and "ncpost serve stopped (exit -9)" in err
    assert not folder.exists() and not (tmp_path / "chart.png").exists()
    assert processes_naming(folder) == []  # no `ncpost serve` of that demo still running


def _a_state(root: Path) -> Path:
    from ncpost.loop.store import Store

    Store(root / "state").close()
    return root / "state"


# (arguments, the path the line names, its problem); FILE is a file, DIR a folder, in tmp_path
PATH_CASES = [
    (["serve", "--inbox", "FILE", "--jobs", "DIR", "--state", "DIR/st"], "FILE",
     "the inbox folder is not a folder"),
    (["serve", "--inbox", "DIR/in", "--jobs", "DIR", "--state", "FILE"], "FILE",
     "the state folder is not a folder"),
    (["gauge", "listen", "--port", "loop://", "--inbox", "FILE"], "FILE",
     "the inbox folder is not a folder"),
    (["gauge", "listen", "--port", "loop://", "--inbox", "DIR", "--state", "FILE"], "FILE",
     "the state folder is not a folder"),
    (["export", "--state", "STATE", "-o", "DIR"], "DIR", "Is a directory"),
    (["replay", str(Path(__file__).parents[2] / "ncpost/data/paper_step.csv"), "-o", "DIR"],
     "DIR", "Is a directory"),
    (["report", "--state", "STATE", "-o", "DIR/x/r.png"], None, None),
]


@pytest.mark.parametrize(("args", "named", "problem"), PATH_CASES,
                         ids=[" ".join(a[:2]) + f" {a[-2]} {a[-1]}" for a, _, _ in PATH_CASES])
def test_a_path_that_cannot_be_one_is_exit_2_naming_it(tmp_path: Path, args, named, problem,
                                                       cli) -> None:
    """A folder where a file is written, a file where a folder is: bad input (exit 2, one line
    naming the path the user gave), not 'error: IsADirectoryError' (exit 1); no temp file."""
    (tmp_path / "FILE").write_text("")
    (tmp_path / "DIR").mkdir()
    state = _a_state(tmp_path)
    argv = [str(state) if a == "STATE" else str(tmp_path / a) if a.split("/")[0] in (
        "FILE", "DIR") else a for a in args]
    if args[0] == "serve":
        argv += ["--profile", "paper_insert_grinder"]
    before = sorted(p.name for p in tmp_path.rglob("*"))
    done = cli(*argv, timeout=30)
    assert done.returncode == 2, done.stderr
    (line,) = done.stderr.strip().splitlines()
    if named is not None:
        assert line == f"ncpost: {tmp_path / named}: {problem}", line
    assert sorted(p.name for p in tmp_path.rglob("*")) == before
