"""The benches behind the README's numbers: each named there exists, and each one starts.

A bench runs for minutes, so CI does not run them; it runs each one's
``--help``, which imports the bench and what it shares with the others
(``benches/members.py``, ``benches/transfer_options.py``) and builds its
command line, where a renamed library function or a broken shared helper
shows first.
"""

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
BENCHES = sorted(p for p in (ROOT / "benches").glob("*.py") if "__main__" in p.read_text())


def test_every_bench_the_readme_names_exists():
    named = set(re.findall(r"python benches/(\w+\.py)", (ROOT / "README.md").read_text()))
    assert len(named) >= 10  # the README's tables come from these
    assert named <= {p.name for p in BENCHES}, named - {p.name for p in BENCHES}


@pytest.mark.parametrize("bench", BENCHES, ids=lambda p: p.name)
def test_bench_starts(bench):
    out = subprocess.run([sys.executable, str(bench), "--help"], capture_output=True, text=True, timeout=120,
                         cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith(f"usage: {bench.name}"), out.stdout[:200]
