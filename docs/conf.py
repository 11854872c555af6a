"""Sphinx configuration of the sb3-pemaddpg documentation (``python -m sphinx -W --keep-going -n -b html docs out``)."""

from __future__ import annotations

import pathlib
import re

import tomllib

# Autodoc imports the installed package (pip install -e ".[docs]" in the same environment); the version is the
# one pyproject.toml gives (an editable install's metadata keeps the version it was installed with).
ROOT = pathlib.Path(__file__).resolve().parents[1]

project = "sb3-pemaddpg"
author = "sb3-pemaddpg developers"
copyright = "2026, sb3-pemaddpg developers"
release = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
version = ".".join(release.split(".")[:2])

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.viewcode",
]

source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
root_doc = "index"
exclude_patterns = ["_build", "Thumbs.db", ".DS_Store"]

myst_enable_extensions = ["colon_fence", "deflist"]
myst_heading_anchors = 3  # [text](page.md#a-heading) links to headings of levels 1-3

# Autodoc: the docstrings are reST (``:param x:``), the signatures' types are shown in the description.
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_typehints_description_target = "documented"
autodoc_default_options = {"members": True, "show-inheritance": True}
autoclass_content = "class"
autodoc_inherit_docstrings = False  # gymnasium's and SB3's own docstrings belong to their documentation

html_theme = "furo"
html_title = f"sb3-pemaddpg {release}"
html_static_path: list[str] = []

# Offline builds: no intersphinx (CI has no internet). Nitpicky mode (-n) checks every internal
# cross-reference; third-party types that autodoc names in signatures cannot resolve without intersphinx.
nitpicky = True
nitpick_ignore_regex = [
    # third-party packages and the standard library (no intersphinx offline)
    (
        r"py:.*",
        r"(th|torch|nn|np|numpy|gym|gymnasium|spaces|stable_baselines3|sb3|pettingzoo|optuna|onnx|onnxruntime"
        r"|supersuit|pathlib|io|collections|typing|importlib)(\..*)?",
    ),
    # their names as the signatures abbreviate them
    (r"py:class", r"Path|Module|Schedule|GymEnv|ParallelEnv|ActionNoise|VecEnv|VecNormalize|BaseCallback|BasePolicy"),
    # type variables of the signatures (Self types of SB3's style)
    (r"py:class", r".*\.(Self\w+|SettingsT)"),
    # private helpers that docstrings name
    (r"py:(meth|attr|func)", r"_\w+"),
    # instance attributes that the docstrings name (set in __init__, so autodoc has no entry for them)
    (r"py:attr", r"beta|agent"),
]

# External links: checked only when asked (SB3_PEMADDPG_DOCS_LINKCHECK=1 with -b linkcheck; CI has no internet).
linkcheck_timeout = 15
linkcheck_anchors = False


def _docstring_substitutions(app, what, name, obj, options, lines):
    """``|TD errors|`` (absolute TD errors) in a docstring is text, not a reST substitution reference."""
    lines[:] = [line.replace(" |TD errors|", r" \|TD errors\|") for line in lines]


#: A Markdown link's relative target: ``[text](../../results/README.md)``, ``[text](../x.csv#anchor)``.
_RELATIVE_LINK = re.compile(r"\]\((\.\./[^)\s#]+)(#[^)\s]*)?\)")


def _repository_file_links(app, docname, source):
    """A link from a page to a repository file outside ``docs/`` (``[results](../../results/README.md)``, which
    GitHub shows as the file) becomes a download link of that file (MyST's ``path:``): MyST reads a ``.md`` target as
    a page and warns that there is none. A target that does not exist, or a folder, is left as written, for MyST's
    warning."""
    page_dir = (pathlib.Path(app.srcdir) / docname).parent

    def rewrite(match):
        target = (page_dir / match.group(1)).resolve()
        outside = not target.is_relative_to(pathlib.Path(app.srcdir).resolve())
        return f"](path:{match.group(1)})" if outside and target.is_file() else match.group(0)

    source[0] = _RELATIVE_LINK.sub(rewrite, source[0])


def setup(app):
    app.connect("autodoc-process-docstring", _docstring_substitutions)
    app.connect("source-read", _repository_file_links)
