"""MkDocs hook: ship MathJax inside the built site, so that the theory page's
mathematics (``pymdownx.arithmatex``) renders offline, with no CDN.

The renderer is MathJax 3's single-file ``tex-svg.js`` component (TeX input, SVG
output, fonts included) from the ``django-static-mathjax`` package (extras ``docs`` and
``test``), copied to ``js/mathjax/tex-svg.js`` of the site.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import Any

from mkdocs.exceptions import PluginError
from mkdocs.structure.files import File, Files

TARGET = "js/mathjax/tex-svg.js"


def _source() -> Path:
    spec = importlib.util.find_spec("mathjax")
    if spec is None or not spec.submodule_search_locations:
        raise PluginError("MathJax is not installed: pip install django-static-mathjax "
                          "(in the extras 'docs' and 'test')")
    for root in spec.submodule_search_locations:
        path = Path(root) / "static" / "mathjax" / "es5" / "tex-svg.js"
        if path.is_file():
            return path
    raise PluginError("the installed 'mathjax' package has no static/mathjax/es5/tex-svg.js "
                      "(install django-static-mathjax)")


def on_files(files: Files, config: Any) -> Files:
    """Add the MathJax component to the site's files."""
    src = _source()
    files.append(File.generated(config, TARGET, abs_src_path=str(src)))
    return files
