"""The docs' walkthroughs, run literally: every ```console block of a page, in order, in one
shell in a new folder; each `$ ` command must succeed and print what the page shows under it
(`...` in a line matches anything there; a line of only `...` any number of lines)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from support.run import ROOT

WALKTHROUGHS = ["README.md", "docs/service.md"]
_MARK = "@@ncpost-docs-command"


def console_commands(markdown: str) -> list[tuple[str, list[str]]]:
    """(command, expected output lines) of every ```console block, in order."""
    steps: list[tuple[str, list[str]]] = []
    for block in re.findall(r"^```console\n(.*?)^```$", markdown, re.M | re.S):
        for line in block.splitlines():
            if line.startswith("$ "):
                steps.append((line[2:], []))
            elif steps:
                steps[-1][1].append(line)
            else:
                raise AssertionError(f"output before any command in a console block: {line!r}")
    return steps


def _line_pattern(expected: str) -> re.Pattern[str]:
    return re.compile(".*?".join(map(re.escape, expected.split("..."))))


def matches(expected: list[str], actual: list[str]) -> bool:
    """`actual` is `expected` with each `...` filled in."""
    if not expected:
        return not actual
    head, rest = expected[0], expected[1:]
    if head == "...":
        return any(matches(rest, actual[i:]) for i in range(len(actual) + 1))
    return bool(actual) and bool(_line_pattern(head).fullmatch(actual[0])) and matches(
        rest, actual[1:])


def run_walkthrough(steps: list[tuple[str, list[str]]], folder: Path
                    ) -> list[tuple[list[str], int]]:
    """Output lines (stdout and stderr) and exit code of each command, all run by one bash in
    `folder`."""
    script = "exec 2>&1\n" + "".join(f"echo {_MARK} {i}\n{command}\necho {_MARK} rc $?\n"
                     for i, (command, _) in enumerate(steps))
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}",
           "TMPDIR": str(folder)}
    done = subprocess.run(["bash", "-c", script], cwd=folder, env=env, capture_output=True,
                          text=True, timeout=300, stdin=subprocess.DEVNULL)
    results: list[tuple[list[str], int]] = []
    for chunk in done.stdout.split(f"{_MARK} ")[1:]:
        head, _, body = chunk.partition("\n")
        if head.startswith("rc "):
            results[-1] = (results[-1][0], int(head[3:]))
        else:
            results.append((body.splitlines(), -1))
    assert len(results) == len(steps), done.stderr
    return results


def test_console_blocks_are_read_as_commands_and_outputs() -> None:
    page = "text\n```console\n$ echo a\na\n$ true\n```\n```\n$ not console\n```\n"
    assert console_commands(page) == [("echo a", ["a"]), ("true", [])]
    assert matches(["a ... c", "...", "z"], ["a b c", "x", "y", "z"])
    assert not matches(["a ... c"], ["a b d"]) and not matches(["a"], ["a", "b"])


@pytest.mark.slow
@pytest.mark.parametrize("page", WALKTHROUGHS)
def test_walkthrough_runs_as_written(page: str, tmp_path: Path) -> None:
    steps = console_commands((ROOT / page).read_text(encoding="utf-8"))
    assert steps, f"{page} has no console block"
    for (command, expected), (actual, code) in zip(steps, run_walkthrough(steps, tmp_path),
                                                   strict=True):
        assert code == 0, f"{page}: `{command}` exited {code}:\n" + "\n".join(actual)
        assert matches(expected, actual), (
            f"{page}: `{command}` printed\n" + "\n".join(actual)
            + "\nbut the page shows\n" + "\n".join(expected))


def test_the_interface_page_names_every_alarm_kind() -> None:
    """The list of alarm kinds in docs/interface.md is the closed set the service raises."""
    from ncpost.loop.alarms import AlarmKind

    text = (ROOT / "docs" / "interface.md").read_text(encoding="utf-8")
    start = text.index("`kind` is\none of ")
    listed = set(re.findall(r"`([a-z_]+)`", text[start:text.index("service.hold_on", start)]))
    assert {kind.value for kind in AlarmKind} <= listed
