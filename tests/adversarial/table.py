"""Print issue 34's adversarial battery as a table: case | outcome (| seconds, peak MB).

    python tests/adversarial/table.py                # this checkout
    python tests/adversarial/table.py --code DIR     # another checkout's urdfcal/ (e.g. git archive of main)
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from adversarial_cases import ROOT, build_cases, judge, order, prepare  # noqa: E402


def _recorder(code: Path, out: Path, *extra: str):
    """``record --source stdin`` of ``code`` (run in --out's folder: the current folder comes
    first on a ``python -m`` path)."""
    import os
    import subprocess

    env = dict(os.environ, PYTHONPATH=str(code), OPENBLAS_NUM_THREADS="1", PYTHONUNBUFFERED="1")
    return subprocess.Popen([sys.executable, "-m", "urdfcal", "record", "ur5", "--tool-frame", "tool0", "--source",
                             "stdin", "--out", str(out), *extra], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, env=env, text=True, cwd=out.parent)


def races(code: Path, d: Path) -> list[str]:
    """The two races as table rows: two recorders on one --out (both started, then both fed
    their streams at once), and a symbolic link planted after the start."""
    import os
    import time

    from adversarial_cases import stream_csv

    from urdfcal.model.robot import load_robot

    stream = stream_csv(load_robot("ur5"))
    out = d / "race.csv"
    a = _recorder(code, out)
    time.sleep(3.0)  # the first is up (imports done, --out checked)
    b = _recorder(code, out)
    time.sleep(3.0)
    start = time.monotonic()
    for p in (a, b):
        try:
            p.stdin.write(stream)
            p.stdin.close()
        except BrokenPipeError:  # refused at the start: it no longer reads
            pass
        p.stdin = None
    outs = [p.communicate(timeout=120) for p in (a, b)]
    rows = len([x for x in out.read_text().splitlines() if x and not x.startswith(("#", "point"))]) if out.exists() else 0
    captured = sum(int(o.split("stream ended: ")[1].split()[0]) for o, _ in outs if "stream ended: " in o)
    err = next((e.strip().splitlines()[-1] for _, e in outs if e.strip()), "")
    first = (f"| two recorders on one --out | exits {a.returncode} and {b.returncode}; {captured} rows captured, "
             f"{rows} in the file{'; ' + err.removeprefix('urdfcal: error: ')[:90] if err else ''} | "
             f"{time.monotonic() - start:.1f} | |")
    out2, victim = d / "plant.csv", d / "plant_victim.txt"
    victim.write_text("precious\n")
    c = _recorder(code, out2)
    time.sleep(3.0)
    if os.path.lexists(out2):
        out2.unlink()
    os.symlink(victim, out2)
    c.communicate(stream, timeout=120)
    changed = victim.read_text() != "precious\n"
    second = (f"| a symlink planted as --out after record started | exit {c.returncode}; the link's target "
              f"{'OVERWRITTEN' if changed else 'unchanged'} | | |")
    return [first, second]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--code", type=Path, default=ROOT, help="folder holding the urdfcal/ package to run")
    ap.add_argument("-k", default="", help="only cases whose name contains this")
    args = ap.parse_args()
    print("| case | outcome | s | MB |\n|---|---|---|---|")
    failed = 0
    with tempfile.TemporaryDirectory() as d:
        for case in order(build_cases(Path(d))):
            if args.k not in case.name:
                continue
            try:
                prepare(case, args.code, Path(d))
            except AssertionError as exc:
                print(f"| {case.name} | set-up failed: {str(exc).strip().splitlines()[-1][:100]} | | |", flush=True)
                continue
            ok, outcome, run = judge(case, args.code, Path(d))
            failed += not ok
            mark = "" if ok else "FAIL: "
            print(f"| {case.name} | {mark}{outcome.replace('|', '/')} | {run.seconds:.1f} | {run.rss_mb:.0f} |",
                  flush=True)
        for line in races(args.code, Path(d)):
            print(line, flush=True)
    print(f"\n{failed} case(s) failed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
