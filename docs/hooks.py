"""MkDocs hooks: the home page is README.md, and the layers page lists the package as it is.

The README stays the one copy of the landing text, its links into docs/ made relative to docs/;
``mkdocs build --strict`` then checks them like any page's. The layers page gets each layer's
package docstring and every module's docstring (mkdocstrings directives written from the source
tree), so a new module appears without editing the page.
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


# top-down, as in pyproject's [tool.importlinter] layers contract
LAYERS = ("cli", "design", "outputs", "fit", "session", "model")
_MARKER = "<!-- layers:"


def _directive(name: str, heading_level: int, root: bool) -> str:
    options = ["    options:", "      members: false", f"      heading_level: {heading_level}"]
    if root:
        options += ["      show_root_heading: false", "      show_root_toc_entry: false"]
    return "\n".join([f"::: {name}", *options, ""])


def layer_blocks(package: Path) -> str:
    """Markdown: per layer a section with its package docstring, then one entry per module."""
    out = []
    for layer in LAYERS:
        out += [f"## `urdfcal.{layer}`", "", _directive(f"urdfcal.{layer}", 2, root=True)]
        for module in sorted(p.stem for p in (package / layer).glob("*.py") if p.stem != "__init__"):
            out.append(_directive(f"urdfcal.{layer}.{module}", 3, root=False))
    out += ["## `urdfcal.files` and `urdfcal.errors`", "",
            _directive("urdfcal.files", 3, root=False), _directive("urdfcal.errors", 3, root=False)]
    out += ["## `urdfcal._records` and `urdfcal._lazy`", "",
            _directive("urdfcal._records", 3, root=False), _directive("urdfcal._lazy", 3, root=False)]
    return "\n".join(out)


def on_page_markdown(markdown: str, page, config, files) -> str:
    if page.file.src_uri != "layers.md":
        return markdown
    start = markdown.index(_MARKER)
    end = markdown.index("-->", start) + len("-->")
    package = Path(config.config_file_path).parent / "urdfcal"
    return markdown[:start] + layer_blocks(package) + markdown[end:]


_SPHINX_ROLE = re.compile(r":(?:py:)?(?:func|class|meth|mod|attr|data|exc|obj):(<code>)~?")


def on_page_content(html: str, page, config, files) -> str:
    """Docstrings name things with Sphinx roles (``:func:`x` ``, ``:class:`~a.B` ``); show just the code."""
    return _SPHINX_ROLE.sub(r"\1", html)
