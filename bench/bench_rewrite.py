"""Rewrite throughput and memory on big generated grinding programs.

    python bench/bench_rewrite.py [--dialect fanuc|sinumerik|linuxcnc] [--mb 50] [--big-mb 200]

In one run: rewrites a generated program of `--mb` MB (the paper's periphery-grinding cycle,
pass after pass) with `rewrite_file`, and copies it line by line in plain Python, printing MB/s
for both and their ratio; then the peak resident memory of a fresh process rewriting the
`--mb` and the `--big-mb` program (against a process that only imports ncpost). Files are made
in a temporary folder and deleted.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from decimal import Decimal
from pathlib import Path

from ncpost.gcode import rewrite_file
from ncpost.profile import load_profile
from ncpost.sim import samples

PROFILES = {"fanuc": "paper_insert_grinder", "sinumerik": "insert_grinder_sinumerik",
            "linuxcnc": "insert_grinder_linuxcnc"}
OFFSET = Decimal("0.0016")


def generate(path: Path, dialect: str, megabytes: float) -> int:
    """A long grinding program: the paper's cycle with pass after pass of shrinking stock."""
    target = int(megabytes * 1_000_000)
    written = 0

    def passes():
        number = 0
        while written < target:
            yield f"PASS {number}", 0.2 - number % 100 * 0.002, 120
            number += 1

    with open(path, "w", encoding="utf-8", newline="") as out:
        for line in samples.program(dialect, passes()):
            out.write(line)
            written += len(line)
    return path.stat().st_size


def copy_lines(source: Path, target: Path) -> None:
    with open(source, encoding="utf-8", newline="") as lines, \
            open(target, "w", encoding="utf-8", newline="") as out:
        for line in lines:
            out.write(line)


def count_lines(path: Path) -> int:
    with open(path, "rb") as data:
        return sum(block.count(b"\n") for block in iter(lambda: data.read(1 << 20), b""))


def timed(action, *args) -> float:
    start = time.perf_counter()
    action(*args)
    return time.perf_counter() - start


def peak_rss_mb(code: str, *args: str) -> float:
    """Peak resident memory of a fresh Python process running `code`: its own VmHWM (rusage
    would also count the memory of the forking parent)."""
    report = (
        "\nfor _line in open('/proc/self/status'):\n"
        "    if _line.startswith('VmHWM:'): print(int(_line.split()[1]))"
    )
    done = subprocess.run([sys.executable, "-c", code + report, *args], capture_output=True,
                          text=True, check=True)
    return int(done.stdout.split()[-1]) / 1024


REWRITE = (
    "import sys; from decimal import Decimal; from pathlib import Path\n"
    "from ncpost.gcode import rewrite_file; from ncpost.profile import load_profile\n"
    "rewrite_file(Path(sys.argv[1]), Decimal(sys.argv[3]), load_profile(sys.argv[4]),"
    " Path(sys.argv[2]))"
)
IMPORT_ONLY = "import ncpost.gcode, ncpost.gcode.fast, ncpost.profile"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dialect", choices=sorted(PROFILES), default="fanuc")
    parser.add_argument("--mb", type=float, default=50)
    parser.add_argument("--big-mb", type=float, default=200)
    options = parser.parse_args()
    profile_name = PROFILES[options.dialect]
    profile = load_profile(profile_name)
    with tempfile.TemporaryDirectory(prefix="ncpost-bench-") as folder:
        master, out, copy = (Path(folder) / name for name in ("master", "out", "copy"))
        size = generate(master, options.dialect, options.mb)
        mb = size / 1e6
        copy_lines(master, copy)  # warm the page cache for both
        rewrite_s = timed(rewrite_file, master, OFFSET, profile, out)
        copy_s = timed(copy_lines, master, copy)
        rewrite_rate, copy_rate = mb / rewrite_s, mb / copy_s
        print(f"program: {options.dialect}, {mb:.1f} MB, {count_lines(master)} lines, "
              f"offset {OFFSET} mm")
        print(f"rewrite_file:      {rewrite_rate:7.1f} MB/s ({rewrite_s:.2f} s)")
        print(f"plain line copy:   {copy_rate:7.1f} MB/s ({copy_s:.2f} s)")
        print(f"ratio:             {rewrite_rate / copy_rate:7.3f} of a plain copy")
        out.unlink()
        copy.unlink()
        base = peak_rss_mb(IMPORT_ONLY)
        small = peak_rss_mb(REWRITE, str(master), str(out), str(OFFSET), profile_name)
        out.unlink()
        big_size = generate(master, options.dialect, options.big_mb)
        big = peak_rss_mb(REWRITE, str(master), str(out), str(OFFSET), profile_name)
        print(f"peak RSS, import only:        {base:6.2f} MB")
        print(f"peak RSS, rewrite {mb:5.0f} MB:    {small:6.2f} MB")
        print(f"peak RSS, rewrite {big_size / 1e6:5.0f} MB:    {big:6.2f} MB")


if __name__ == "__main__":
    main()
