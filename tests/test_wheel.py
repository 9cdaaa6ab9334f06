"""The wheel carries what urdfcal needs at run time (profiles, real data): build it, install it
outside the checkout, and run ``urdfcal demo`` from another folder with that copy."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

CHECKOUT = Path(__file__).resolve().parents[1]


def _run(argv, cwd, env, timeout=120):
    return subprocess.run(argv, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)


def test_wheel_install_runs_demo_from_elsewhere(tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(CHECKOUT / name, src / name)
    for folder in ("urdfcal", "robots"):  # robots/ travels in the wheel as urdfcal.robots
        shutil.copytree(CHECKOUT / folder, src / folder, ignore=shutil.ignore_patterns("__pycache__"))
    dist, site, elsewhere = tmp_path / "dist", tmp_path / "site", tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    build = _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index", "-q",
                  "-w", str(dist), str(src)], elsewhere, env)
    assert build.returncode == 0, build.stderr[-2000:]
    wheel = next(dist.glob("urdfcal-*.whl"))
    install = _run([sys.executable, "-m", "pip", "install", "--no-deps", "--no-index", "-q", "--target", str(site), str(wheel)],
                   elsewhere, env)
    assert install.returncode == 0, install.stderr[-2000:]
    shutil.rmtree(src)  # nothing of a source tree is left to fall back on

    env["PYTHONPATH"] = str(site)  # ahead of the editable install's finder (appended to sys.meta_path)
    where = _run([sys.executable, "-c", "import urdfcal, urdfcal.model.robot as r, urdfcal.fit.realdata as d; "
                  "print(urdfcal.__file__); print(r.PROFILES_DIR); print(d.DATA_DIR)"], elsewhere, env)
    assert where.returncode == 0, where.stderr
    for line in where.stdout.split():
        assert Path(line).is_relative_to(site) and Path(line).exists(), where.stdout
    assert not any(Path(p).is_relative_to(CHECKOUT) for p in where.stdout.split())

    demo = _run([sys.executable, str(site / "bin" / "urdfcal"), "demo"], elsewhere, env)
    assert demo.returncode == 0, demo.stderr[-2000:]
    rms = dict(re.findall(r"^\s+(nominal|calibrated)\s+RMS\s+([0-9.]+) mm", demo.stdout, flags=re.M))
    assert float(rms["calibrated"]) < float(rms["nominal"]), demo.stdout
    real = _run([sys.executable, str(site / "bin" / "urdfcal"), "demo", "--real"], elsewhere, env)
    assert real.returncode == 0, real.stderr[-2000:]
    mean = next(line for line in real.stdout.splitlines() if line.startswith("mean")).split()
    assert float(mean[2]) < 0.526 < float(mean[1])  # the held-out table, from the shipped recording
