"""The documentation site builds strictly (``mkdocs build --strict``), documents every public name,
and a broken link, anchor or API reference fails the build; the README stays short and starts with
the two set-up lines that CI and users run."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import yaml

import urdfcal

ROOT = Path(__file__).resolve().parents[1]


def _build(config: Path, site: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-f", str(config), "-d", str(site)],
                          cwd=config.parent, capture_output=True, text=True, env={**os.environ, "NO_MKDOCS_2_WARNING": "1"})


def test_site_builds_strictly_with_every_public_name(tmp_path):
    run = _build(ROOT / "mkdocs.yml", tmp_path / "site")
    assert run.returncode == 0, run.stderr[-3000:]
    site = tmp_path / "site"
    api = (site / "api.html").read_text(encoding="utf-8")
    documented = set(re.findall(r'id="urdfcal\.(\w+)"', api))
    public = {name for name in urdfcal.__all__ if name != "__version__"}
    assert public <= documented, f"not on the API page: {sorted(public - documented)}"
    # the home page is the README, its links into docs/ rewritten, and its picture travels with the site
    home = (site / "index.html").read_text(encoding="utf-8")
    assert "urdfcal demo" in home and 'href="method.html"' in home and 'src="view_after.png"' in home
    assert (site / "view_after.png").read_bytes() == (ROOT / "docs" / "view_after.png").read_bytes()
    # the layers page carries every layer's package docstring (what it may import) and every module
    layers = (site / "layers.html").read_text(encoding="utf-8")
    assert layers.count("May import") == 6
    for module in (ROOT / "urdfcal").glob("*/[!_]*.py"):
        assert f'id="urdfcal.{module.parent.name}.{module.stem}"' in layers, module
    assert ":func:" not in api and ":class:" not in layers  # Sphinx roles shown as plain code


def _project_config_with_pages(tmp_path: Path, pages: dict[str, str]) -> Path:
    """The project's own mkdocs settings (validation, plugins) on a tmp docs folder holding ``pages``."""
    config = yaml.safe_load((ROOT / "mkdocs.yml").read_text(encoding="utf-8"))
    docs = tmp_path / "docs"
    docs.mkdir()
    for name, text in pages.items():
        (docs / name).write_text(text, encoding="utf-8")
    config.update(docs_dir=str(docs), nav=list(pages), hooks=[])
    config["plugins"][1]["mkdocstrings"]["handlers"]["python"]["paths"] = [str(ROOT)]
    path = tmp_path / "mkdocs.yml"
    path.write_text(yaml.safe_dump(config), encoding="utf-8")
    return path


def test_strict_build_fails_on_a_broken_link_or_anchor(tmp_path):
    config = _project_config_with_pages(tmp_path, {
        "index.md": "# Home\n\n[gone](no-such-page.md) and [no anchor](other.md#no-such-section)\n",
        "other.md": "# Other\n\n## A section\n",
    })
    run = _build(config, tmp_path / "site")
    assert run.returncode != 0
    assert "no-such-page.md" in run.stderr and "no-such-section" in run.stderr, run.stderr[-3000:]


def test_strict_build_fails_on_a_missing_api_reference(tmp_path):
    config = _project_config_with_pages(tmp_path, {"index.md": "# API\n\n::: urdfcal.calibrate\n\n::: urdfcal.no_such_name\n"})
    run = _build(config, tmp_path / "site")
    assert run.returncode != 0
    assert "urdfcal.no_such_name" in run.stderr and "urdfcal.calibrate" not in run.stderr, run.stderr[-3000:]


def test_readme_is_short_and_starts_with_the_setup_lines():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert len(readme.splitlines()) <= 250
    first_block = readme.split("```bash\n", 1)[1].split("```", 1)[0]
    assert first_block == (
        "python3 -m venv .venv && . .venv/bin/activate && pip install -e . && urdfcal demo\n"
        "python3 -m venv .venv && . .venv/bin/activate && pip install -e '.[test]' && python -m pytest -q\n"
    )
    assert readme.index("```bash") < readme.index("## ")  # the set-up lines come first


def test_readme_python_lines_are_the_package_docstrings():
    """The README's Python example is the one in urdfcal's docstring (which test_api runs)."""
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    block = readme.split("```python\n", 1)[1].split("```", 1)[0].splitlines()
    doc = [line.strip() for line in urdfcal.__doc__.split("::", 1)[1].strip().split("\n\n", 1)[0].splitlines()]
    assert len(block) == 6 and block == doc


def test_readme_python_example_runs_as_written(tmp_path):
    """The README's Python block, run as written in a fresh process from a copy of what a clone
    has (examples/): exit 0, a GOOD summary, and the URDF written."""
    import shutil

    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    block = readme.split("```python\n", 1)[1].split("```", 1)[0]
    shutil.copytree(ROOT / "examples", tmp_path / "examples")
    run = subprocess.run([sys.executable, "-c", block], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    assert "verdict: GOOD" in run.stdout and (tmp_path / "ur5_calibrated.urdf").is_file(), run.stdout
