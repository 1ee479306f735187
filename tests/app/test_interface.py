"""docs/interface.md is the one reference of the interface: its commands table names exactly
the commands and options the command line has, and its law table exactly the registered laws."""

from __future__ import annotations

import re
import subprocess

from support.run import ROOT

from ncpost.cli import command_tree
from ncpost.laws import LAWS

PAGE = ROOT / "docs" / "interface.md"
_OWN = {"--help", "--version"}  # on every command, said once above the table


def code_commands() -> dict[str, set[str]]:
    """'gauge emulate' -> its long options, for every leaf command."""
    found: dict[str, set[str]] = {}
    pending = [("", command_tree())]
    while pending:
        path, command = pending.pop()
        subs = getattr(command, "commands", {})
        if not subs:
            found[path] = {o for p in command.params for o in (*p.opts, *p.secondary_opts)
                           if o.startswith("--")}
            found[path] -= _OWN
        pending += [(f"{path} {name}".strip(), sub) for name, sub in subs.items()]
    return found


def documented_commands() -> dict[str, set[str]]:
    section = PAGE.read_text().split("## 2. Commands", 1)[1].split("\n## ", 1)[0]
    found: dict[str, set[str]] = {}
    for row in re.findall(r"^\| `([^`]+)` \|((?:[^|\\]|\\.)*)\|", section, re.M):
        name = " ".join(re.match(r"[a-z][a-z -]*[a-z]", row[0]).group().split())
        found[name] = set(re.findall(r"(?<![\w-])--[a-z][a-z-]*", row[1]))
    return found


def test_the_commands_table_names_every_command_and_option_and_no_other() -> None:
    code, page = code_commands(), documented_commands()
    assert sorted(page) == sorted(code), "docs/interface.md section 2 commands differ"
    for name, options in code.items():
        assert page[name] == options, (
            f"`ncpost {name}`: not in docs/interface.md: {sorted(options - page[name])}; "
            f"there but not in the code: {sorted(page[name] - options)}")


def test_the_law_table_names_the_registered_laws_and_their_parameters() -> None:
    section = PAGE.read_text().split("## 5. Laws", 1)[1].split("\n## ", 1)[0]
    rows = dict(re.findall(r"^\| `([a-z]+)` \|[^|]*\|([^|\n]*)\|", section, re.M))
    assert list(rows) == list(LAWS)
    for name, cls in LAWS.items():
        assert re.findall(r"`(\w+)`", rows[name]) == list(cls.PARAMS), name


def test_the_repository_cites_no_outside_contract() -> None:
    files = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True,
                           check=True).stdout.split()
    cited = [name for name in files if (ROOT / name).is_file() and not name.endswith(".png")
             and re.search(r"CONTRACT\.md|\.\./shared|contract section",
                           (ROOT / name).read_text(errors="replace"), re.I)
             and name != "tests/app/test_interface.py"]
    assert cited == []
