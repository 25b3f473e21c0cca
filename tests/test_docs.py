"""The documentation: every exported name documented, every code example run.

The API reference is generated from ``octoskill.__all__`` (docs/conf.py);
here Sphinx builds it with warnings as errors and the built inventory
(``objects.inv``) is read back: each exported name must be in it, as what it
is, with a docstring. Set ``OCTOSKILL_DOCS_HTML`` to a finished build (CI
builds the whole site, gallery included) to read that one instead of
building the pages without running the gallery. The pages' ``>>>`` examples
run as doctests.
"""

import doctest
import inspect
import os
import subprocess
import sys
import zlib
from pathlib import Path

import octoskill
import pytest

DOCS = Path(__file__).resolve().parent.parent / "docs"
ROLES = {"class": "py:class", "function": "py:function", "module": "py:module", "data": "py:data"}


def _sphinx_available():
    try:
        import numpydoc  # noqa: F401
        import sphinx  # noqa: F401
        import sphinx_gallery  # noqa: F401
    except ImportError:
        return False
    return True


@pytest.fixture(scope="module")
def html(tmp_path_factory):
    given = os.environ.get("OCTOSKILL_DOCS_HTML")
    if given:
        return Path(given)
    if not _sphinx_available():
        reason = 'the docs extra is not installed (pip install ".[docs]")'
        if os.environ.get("CI"):
            pytest.fail(f"{reason}; CI must build the documentation")
        pytest.skip(reason)
    out = tmp_path_factory.mktemp("docs") / "html"
    proc = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html",
                           "-D", "plot_gallery=0", str(DOCS), str(out)],
                          capture_output=True, text=True, env={**os.environ, "MPLBACKEND": "Agg"})
    assert proc.returncode == 0, proc.stderr[-4000:]
    return out


def _inventory(path: Path) -> dict:
    """objects.inv as {name: role} (Sphinx's format: four header lines, then zlib text)."""
    data = path.read_bytes()
    header_end = 0
    for _ in range(4):
        header_end = data.index(b"\n", header_end) + 1
    entries = {}
    for line in zlib.decompress(data[header_end:]).decode().splitlines():
        name, role = line.split(" ", 2)[:2]
        entries.setdefault(name, role)
    return entries


def _kind(value) -> str:
    if inspect.isclass(value):
        return "class"
    if inspect.ismodule(value):
        return "module"
    if callable(value):
        return "function"
    return "data"


def test_every_exported_name_is_documented(html):
    inventory = _inventory(html / "objects.inv")
    exported = list(octoskill.__all__)
    documented = []
    for name in exported:
        value = getattr(octoskill, name)
        full = value.__name__ if inspect.ismodule(value) else f"octoskill.{name}"
        if inventory.get(full) == ROLES[_kind(value)] and (inspect.getdoc(value) or "").strip():
            documented.append(name)
    print(f"API reference: {len(documented)} of {len(exported)} names in octoskill.__all__ documented")
    assert len(exported) > 10
    assert sorted(set(exported) - set(documented)) == []
    # and each has its own page
    assert all((html / "generated" / f"octoskill.{name}.html").is_file() for name in exported)


def test_submodules_documented(html):
    inventory = _inventory(html / "objects.inv")
    for module in ("simulate", "datasets"):
        try:
            mod = __import__(f"octoskill.{module}", fromlist=["__all__"])
        except ImportError:
            continue
        assert inventory.get(f"octoskill.{module}") == "py:module"
        # its functions and classes (its constants are described in its own text)
        names = [n for n in getattr(mod, "__all__", []) if callable(getattr(mod, n))]
        assert names
        assert sorted(n for n in names if f"octoskill.{module}.{n}" not in inventory) == []


PAGES = sorted(p for p in DOCS.glob("*.rst") if ">>>" in p.read_text())


@pytest.mark.parametrize("page", PAGES, ids=[p.stem for p in PAGES])
def test_page_examples_run(page, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the examples write files
    monkeypatch.setenv("MPLBACKEND", "Agg")
    result = doctest.testfile(str(page), module_relative=False, verbose=False, report=True,
                              optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.attempted >= 5
    assert result.failed == 0


def test_pages_with_examples_exist():
    assert {p.stem for p in PAGES} >= {"getting_started", "tutorial", "robot"}
