"""Sphinx configuration of the flexrt docs (built by scripts/docs: warnings are errors, references nitpicky)."""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(Path(__file__).parent / "_ext")]

import flexrt  # noqa: E402

project = "flexrt"
author = "the flexrt authors"
copyright = "the flexrt authors"  # noqa: A001 (Sphinx's name)
release = getattr(flexrt, "__version__", "")

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx_copybutton",
    "flexrt_docs",
]
myst_enable_extensions = ["colon_fence", "deflist"]
myst_heading_anchors = 3
source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
exclude_patterns = ["_build", "_ext"]
root_doc = "index"

# Docstrings' roles (:mod:, :class:, :func:) resolve against the API pages; a role's default is :py:obj:
default_role = "py:obj"
autodoc_member_order = "bysource"
autodoc_typehints = "none"  # signatures stay readable; the types are in the code
autodoc_default_options = {"members": True}
add_module_names = False
autodoc_inherit_docstrings = False  # a library base class's docstring is not ours

nitpicky = True
nitpick_ignore_regex = [
    # outside the project and not documented here (no intersphinx: the build is offline)
    (r"py:.*", r"(numpy|np|scipy|can|canopen|optuna|yaml|matplotlib|numba|psycopg|sqlalchemy)(\..*)?"),
    (r"py:.*", r"(os|sys|time|signal|socket|threading|subprocess|pathlib|typing|collections|argparse|struct|"
               r"dataclasses|json|enum|asyncio|selectors|queue|io|mmap|ctypes|concurrent|multiprocessing)(\..*)?"),
    (r"py:class", r"(int|float|str|bytes|bool|object|type|Exception|ValueError|RuntimeError|OSError|"
                  r"KeyboardInterrupt|BaseException|Path|Any|Callable|Iterator|Iterable|Sequence|Mapping|NoReturn)"),
    (r"py:obj", r"True|False|None"),
]

html_theme = "furo"
html_title = "flexrt"
html_static_path: list[str] = []
html_show_sourcelink = False
