"""Sphinx configuration of the octoskill documentation.

Build: ``python -m sphinx -W --keep-going -b html docs docs/_build/html``
(``pip install ".[docs]"`` first). The API reference (``api.rst``) is
written here at every build from ``octoskill.__all__`` and the submodules
that exist, so that it follows the package; the gallery (``examples/``)
runs every example and embeds its figures and output.
"""

import importlib
import os
import sys
from pathlib import Path

import octoskill

HERE = Path(__file__).resolve().parent

project = "octoskill"
author = "the octoskill authors"
copyright = "2026, the octoskill authors"
release = version = octoskill.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "sphinx.ext.intersphinx",
    "numpydoc",
    "sphinx_gallery.gen_gallery",
    "sphinxarg.ext",
    "myst_parser",
]
source_suffix = {".rst": "restructuredtext"}
exclude_patterns = ["_build", "examples/README.rst"]
templates_path = ["_templates"]

html_theme = "pydata_sphinx_theme"
html_title = f"octoskill {release}"
html_theme_options = {"navigation_with_keys": False, "show_toc_level": 2}
html_static_path = []

autosummary_generate = True
autosummary_ignore_module_all = False  # a submodule's page lists its __all__
autodoc_typehints = "none"  # numpydoc sections say the types
autodoc_default_options = {"inherited-members": False}
numpydoc_show_class_members = False  # autosummary's stub pages list them
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False

intersphinx_mapping = {}  # offline builds: nothing fetched
# results.rst includes a section of the README, whose headings start at level 3
suppress_warnings = ["myst.header"]

# Examples run at every build (a few seconds each); -D plot_gallery=0 skips them.
sphinx_gallery_conf = {
    "examples_dirs": "examples",
    "gallery_dirs": "auto_examples",
    "filename_pattern": r"/plot_",
    "download_all_examples": False,
    "remove_config_comments": True,
    "within_subsection_order": "FileNameSortKey",
    "matplotlib_animations": False,
    "show_memory": False,
    "reset_modules": ("matplotlib",),
}

# Submodules documented beside the package's own names, when they exist.
SUBMODULES = ("simulate", "datasets", "sweep", "primitives", "plots", "report")


def api_names():
    """(name, kind) of every documented object: ``octoskill.__all__``, then the submodules.

    ``kind`` is ``"class"``, ``"function"``, ``"module"`` or ``"data"``.
    """
    names = []
    for name in octoskill.__all__:
        value = getattr(octoskill, name)
        if isinstance(value, type):
            kind = "class"
        elif callable(value):
            kind = "function"
        elif type(value).__name__ == "module":
            kind = "module"
        else:
            kind = "data"
        names.append((name, kind))
    return names


def available_submodules():
    found = []
    for name in SUBMODULES:
        try:
            importlib.import_module(f"octoskill.{name}")
        except ImportError:
            continue
        found.append(name)
    return found


def write_api(app=None):
    """Write ``api.rst``: one autosummary table per kind, every name in ``__all__``."""
    names = api_names()
    lines = [
        ".. Written by docs/conf.py at every build from octoskill.__all__: do not edit.",
        "",
        "API reference",
        "=============",
        "",
        "Everything ``import octoskill`` exports (``octoskill.__all__``, "
        f"{len(names)} names), then the submodules. Every page comes from the docstrings.",
        "",
        ".. currentmodule:: octoskill",
        "",
    ]
    sections = [("class", "Classes"), ("function", "Functions"), ("data", "Constants")]
    for kind, title in sections:
        members = [n for n, k in names if k == kind]
        if not members:
            continue
        lines += [title, "-" * len(title), "", ".. autosummary::", "   :toctree: generated/", ""]
        lines += [f"   {n}" for n in members] + [""]
    modules = sorted({n for n, k in names if k == "module"} | set(available_submodules()))
    if modules:
        lines += ["Submodules", "----------", "", ".. autosummary::", "   :toctree: generated/",
                  "   :template: module.rst", ""]
        lines += [f"   {n}" for n in modules] + [""]
    text = "\n".join(lines)
    path = HERE / "api.rst"
    if not path.exists() or path.read_text() != text:
        path.write_text(text)


def remove_stale_stubs():
    """Delete the stub pages of names no longer exported (pages in no table of contents fail the build).

    Only those: another build of the same sources may be writing the others.
    """
    wanted = {f"octoskill.{n}" for n in octoskill.__all__}
    for name in available_submodules():
        module = importlib.import_module(f"octoskill.{name}")
        wanted.add(f"octoskill.{name}")
        wanted |= {f"octoskill.{name}.{m}" for m in getattr(module, "__all__", [])}
    for stub in (HERE / "generated").glob("octoskill.*.rst"):
        if stub.stem not in wanted:
            stub.unlink(missing_ok=True)


remove_stale_stubs()
write_api()  # before Sphinx reads the sources (autosummary scans them first)


def setup(app):
    os.environ.setdefault("MPLBACKEND", "Agg")
    sys.path.insert(0, str(HERE))
