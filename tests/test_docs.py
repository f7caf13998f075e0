"""The documentation speaks of the code as it is: every file path the README and docs/ cite exists, and
the README's Python example runs as written."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
PATH = re.compile(r"(?<![\w/.-])((?:lexmpc|problems|scripts|tests|docs|\.ci)/[\w/.-]*\w)")


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_every_cited_path_exists(page):
    missing = sorted({m for m in PATH.findall(page.read_text())
                      if not (ROOT / m).exists() and not re.search(r"/[A-Z_]+(/|$)", m)})    # NAME: a placeholder
    assert not missing, f"{page.name} cites paths that do not exist: {missing}"


def test_the_readme_example_runs():
    text = (ROOT / "README.md").read_text()
    block = re.search(r"## In Python\n\n```python\n(.*?)```", text, re.S)
    assert block, "the README has no Python example under 'In Python'"
    out = subprocess.run([sys.executable, "-c", block.group(1)], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert "max_iter" in out.stdout or "converged" in out.stdout


def test_the_benchmark_tables_are_the_benchmarks():
    """The modes table of the README and docs/realtime.md, and the growth, parts and Panda tables of
    docs/realtime.md, are what scripts/bench_tables.py prints from docs/bench/bench.json."""
    out = subprocess.run([sys.executable, "scripts/bench_tables.py", "docs/bench/bench.json"], capture_output=True,
                         text=True, cwd=ROOT, check=True).stdout
    modes, sqp_loops, _, growth, _, parts, panda, panda_parts, *rest = out.split("\n\n")
    realtime = (ROOT / "docs" / "realtime.md").read_text()
    assert modes in (ROOT / "README.md").read_text()
    for table in (modes, sqp_loops, growth, parts, panda.strip(), panda_parts.strip(), *(r.strip() for r in rest)):
        assert table in realtime


def test_the_history_of_the_benchmark_runs_is_the_runs():
    """docs/realtime.md's table of earlier runs is what scripts/bench_history.py prints from the kept
    result files and docs/bench/bench.json."""
    out = subprocess.run([sys.executable, "scripts/bench_history.py"], capture_output=True, text=True, cwd=ROOT,
                         check=True).stdout.strip()
    assert out.count("\n") >= 2 and out in (ROOT / "docs" / "realtime.md").read_text()
