"""MkDocs hook: the site's home page is README.md, with its links into docs/ made relative to docs/.

The README stays the one copy of the landing text; ``mkdocs build --strict`` then checks its links
like any page's.
"""

from __future__ import annotations

import re
from pathlib import Path

from mkdocs.structure.files import File, Files


def on_files(files: Files, config) -> Files:
    readme = Path(config.config_file_path).parent / "README.md"
    text = readme.read_text(encoding="utf-8")
    # ](docs/x.md#a) -> ](x.md#a); README links outside docs/ would be broken links and fail --strict
    text = re.sub(r"\]\(docs/", "](", text)
    files.append(File.generated(config, "index.md", content=text))
    return files


_SPHINX_ROLE = re.compile(r":(?:py:)?(?:func|class|meth|mod|attr|data|exc|obj):(<code>)")


def on_page_content(html: str, page, config, files) -> str:
    """Docstrings name things with Sphinx roles (``:func:`x` ``); show just the code ``x``."""
    return _SPHINX_ROLE.sub(r"\1", html)
