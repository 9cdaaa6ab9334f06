"""The calibration report: a JSON-ready dict built from a result, and its printed summary.

Built from a :class:`~urdfcal.fit.result.CalibrationResult` (``result.report()`` and
``result.summary()`` call it); it names that type for annotations only, so nothing here imports
the result or the calibration at run time.
"""

from __future__ import annotations

import functools
import re
from typing import TYPE_CHECKING

import numpy as np

from ..model.robot import Robot
from ..session.data import Dataset
from .identify import REASON_STRUCTURE

if TYPE_CHECKING:  # the report is built from a result; the result module builds it on request
    from .result import CalibrationResult


def build_report(robot: Robot, dataset: Dataset, result: CalibrationResult) -> dict:
    """Report keys: see docs/data-formats.md, "JSON report". Lengths m (``_mm`` keys in mm), angles rad."""
    dataset = result.dataset  # the rows fitted: outliers (listed by line) are left out
    q = result.quality
    counts = dataset.counts()
    total = counts.sum()
    rms_all = lambda per_point: float(np.sqrt(np.sum(counts * per_point**2) / total))  # noqa: E731
    nominal_phi = np.concatenate([result.model.chain.params.ravel(), result.model.tcp_nominal])
    phi = result.model.phi
    held = result.selection.fixed
    parameters = [
        {"name": result.names[i], "nominal": float(nominal_phi[i]), "estimate": float(phi[i]), "std": float(result.uncertainty.std[i])}
        for i in range(len(phi))
        if held.get(i) != REASON_STRUCTURE
    ]
    from .checks import posterior_covariance
    from .pivot import group_means

    positions = group_means(result.model.tips(dataset.angles), dataset.group, dataset.n_points)  # for `check --point-from`
    distances = []
    if dataset.distances:
        from .evaluate import consistency

        before = consistency(result.model.nominal_tips(dataset.angles), dataset).distance_errors
        after = consistency(result.model.tips(dataset.angles), dataset).distance_errors
        distances = [{"a": d.a, "b": d.b, "metres": d.metres, "error_before_mm": float(b * 1e3),
                      "error_after_mm": float(a * 1e3)} for d, b, a in zip(dataset.distances, before, after)]
    return {
        "robot": robot.name,
        "urdf": str(robot.urdf_path),
        "base_frame": robot.base_frame,
        "tool_frame": robot.tool_frame,
        "tcp": result.model.tcp.tolist(),
        "tcp_pivot_nominal": result.model.tcp_nominal.tolist(),
        "criterion_before": result.scatter.criterion_before,
        "criterion_after": result.scatter.criterion_after,
        "rms_scatter_before_mm": rms_all(result.scatter.rms_before) * 1e3,
        "rms_scatter_after_mm": rms_all(result.scatter.rms_after) * 1e3,
        "per_point": [
            {
                "label": lab,
                "samples": int(c),
                "rms_before_mm": float(b * 1e3),
                "rms_after_mm": float(a * 1e3),
                "position": X.tolist(),
            }
            for lab, c, b, a, X in zip(dataset.labels, counts, result.scatter.rms_before, result.scatter.rms_after, positions)
        ],
        "distances": distances,
        "identified": result.identified_names,
        "fixed": [{"name": result.names[i], "reason": why} for i, why in held.items() if why != REASON_STRUCTURE],
        "scale": result.selection.scale,
        "parameters": parameters,
        "damped": result.uncertainty.damped,
        "noise_sigma_mm": result.uncertainty.sigma * 1e3,
        "covariance": posterior_covariance(result.solve.jac, result.uncertainty.sigma, result.uncertainty.std,
                                           result.selection.identified).tolist(),  # of "identified", m and rad
        "predicted_tip_rms_mm": result.uncertainty.predicted_tip_rms * 1e3,
        "predicted_workspace_rms_mm": q.predicted_workspace_rms * 1e3,
        "predicted_workspace_bound_mm": None if q.predicted_workspace_bound is None else q.predicted_workspace_bound * 1e3,
        "nominal_workspace_rms_mm": q.nominal_workspace_rms * 1e3,
        "verdict": {"outcome": q.verdict_outcome(), "weak": q.weak, "improves": q.improves,
                    "improvement": q.improvement, "text": q.verdict(), "advice": q.advice,
                    "nominal": None if q.nominal is None else {
                        "from_tolerances_mm": q.nominal.from_tolerances * 1e3,
                        "from_scatter_mm": None if q.nominal.from_scatter is None else q.nominal.from_scatter * 1e3,
                        "scatter_ratio": q.nominal.scatter_ratio, "used": q.nominal.used, "text": q.nominal.describe()},
                    "fit_change_mm": None if q.fit_change_rms is None else q.fit_change_rms * 1e3,
                    **_judgement(q.judgement)},
        "crossval": None if q.crossval is None else {
            "points": [{"label": t.label, "samples": t.samples, "statistic": t.statistic, "dof": t.dof,
                        "limit": t.limit, "rms_mm": t.rms * 1e3, "passed": t.passed} for t in q.crossval.points],
            "distances": [{"a": t.a, "b": t.b, "metres": t.given, "predicted_without": t.predicted, "std": t.std,
                           "z": t.z} for t in q.crossval.distances],
            "agrees": q.crossval.agrees},
        "prior_test": None if q.prior_test is None else {
            "statistic": q.prior_test.statistic, "dof": q.prior_test.dof, "bound": q.prior_test.bound},
        "distance_tests": [{"a": t.a, "b": t.b, "metres": t.given, "predicted_without": t.predicted, "std": t.std,
                            "z": t.z} for t in q.distance_tests],
        "notes": list(q.notes),
        "prior_scale": q.prior_scale,
        "compliance": None if q.compliance is None else {
            "used": q.compliance.used, "log_bayes_factor": q.compliance.log_bayes_factor,
            "rad_per_nm": q.compliance.values, "std": q.compliance.std, "reason": q.compliance.reason},
        "iterations": result.solve.passes,
        "converged": result.solve.converged,
        "message": result.solve.message,
        "condition_number": result.uncertainty.condition_number,
        "samples": int(dataset.n_samples),
        "points": int(dataset.n_points),
        "outliers": result.outliers,
        "rejections": [{"line": r.line, "point": r.point, "stage": r.stage, "distance_mm": r.distance * 1e3,
                      "reason": r.reason} for r in result.rejections],
        "robust": _robust(result),
    }


DOWN_WEIGHTED = 0.5
"""A row whose robust weight is below this is listed as down-weighted in the summary."""
SUMMARY_ROWS = 10
"""The summary lists at most this many down-weighted rows (the lowest weights); the report has all."""


def _robust(result: CalibrationResult) -> dict | None:
    """The robust stage: loss, scale, limits, and every fitted row's weight (by CSV line)."""
    rw = result.robust
    if rw is None:
        return None
    ds = result.dataset
    rows = [{"line": int(ds.lines[j]), "point": ds.labels[ds.group[j]], "distance_mm": float(rw.distances[j] * 1e3),
             "weight": float(rw.weights[j])} for j in range(len(rw.weights))] if rw.reweighted else []
    return {
        "reweighted": rw.reweighted, "loss": rw.loss, "c": rw.c, "scale_mm": rw.scale * 1e3,
        "gate_mm": rw.gate * 1e3, "gross_limit_mm": rw.limit * 1e3, "effective_samples": rw.effective_samples,
        "effective_dof": rw.effective_dof, "down_weighted": sum(1 for r in rows if r["weight"] < DOWN_WEIGHTED),
        "weights": rows,
    }


@functools.cache
def _scalar_list() -> re.Pattern:
    """A JSON list of plain values (compiled when a report is first written, not at import)."""
    return re.compile(r"\[\s*((?:-?[0-9][0-9.eE+-]*|true|false|null|\"[^\"\n]*\")(?:,\s*(?:-?[0-9][0-9.eE+-]*|true|false|null|\"[^\"\n]*\"))*)\s*\]")


def dumps(report: dict) -> str:
    """The report as indented JSON, with lists of plain values (line numbers, vectors) kept on
    one line so that they read, and grep, as one line."""
    import json  # only when a report is written (a calibrate without --report needs no json)

    text = json.dumps(report, indent=2)
    return _scalar_list().sub(lambda m: re.sub(r"\[\s+", "[", re.sub(r"\s+\]", "]", re.sub(r",\n\s*", ", ", m.group(0)))),
                            text) + "\n"


def summary_lines(report: dict, written_to: str | None = None) -> list[str]:
    """A short human-readable before/after summary of a report; ``written_to`` names the JSON
    report file if one is written (the damped directions are then referred to it, else named)."""
    lines = [
        f"{report['samples']} samples on {report['points']} points; "
        f"{len(report['identified'])} parameters identified; scale: {report['scale']}",
        f"TCP in {report['tool_frame']}: [{', '.join(f'{v:.6f}' for v in report['tcp'])}] m",
        f"criterion J: {report['criterion_before']:.6e} -> {report['criterion_after']:.6e} m^2",
        f"RMS scatter: {report['rms_scatter_before_mm']:.4f} -> {report['rms_scatter_after_mm']:.4f} mm "
        f"(noise estimate {report['noise_sigma_mm']:.4f} mm per axis, predicted tip error "
        f"{report['predicted_tip_rms_mm']:.4f} mm)",
    ]
    for p in report["per_point"]:
        lines.append(f"  point {p['label']:<16} {p['samples']:4d} samples  {p['rms_before_mm']:8.4f} -> {p['rms_after_mm']:8.4f} mm")
    for d in report["distances"]:
        lines.append(f"  distance {d['a']}-{d['b']} {d['metres']:.4f} m: error {d['error_before_mm']:+.4f} -> {d['error_after_mm']:+.4f} mm")
    if report.get("prior_scale"):
        ps = report["prior_scale"]
        lines.append("prior scale (chosen by the data, x the stated tolerances): "
                     + ", ".join(f"{k} {v:.2f}" for k, v in ps.items()))
    if report["damped"]:
        where = (f"see {written_to} 'damped'" if written_to else
                 "mainly " + ", ".join(d["components"][0]["name"] for d in report["damped"]))
        lines.append(f"{len(report['damped'])} weakly observed direction(s) held near nominal by the prior ({where})")
    lines.append(f"{'converged' if report['converged'] else 'NOT converged'} in {report['iterations']} iterations; "
                 f"condition number {report['condition_number']:.3g}")
    if report["outliers"]:
        lines.append(f"rejected rows (CSV lines): {', '.join(map(str, report['outliers']))}")
        for o in report["rejections"]:
            lines.append(f"  line {o['line']}: {o['reason']}")
    robust = report.get("robust")
    if robust and robust["reweighted"]:
        low = sorted((r for r in robust["weights"] if r["weight"] < DOWN_WEIGHTED), key=lambda r: r["weight"])
        why = (f"Student-t, nu = {robust['c'] ** 2:.3g} by likelihood" if robust["loss"] == "t"
               else f"{robust['loss']}; some row beyond the Gaussian limit {robust['gate_mm']:.3f} mm")
        lines.append(f"robust weights ({why}, scale {robust['scale_mm']:.4f} mm): {len(low)} of "
                     f"{len(robust['weights'])} rows below "
                     f"{DOWN_WEIGHTED}, {robust['effective_samples']:.1f} effective rows; gross limit "
                     f"{robust['gross_limit_mm']:.2f} mm")
        for r in low[:SUMMARY_ROWS]:
            lines.append(f"  line {r['line']}: weight {r['weight']:.3f} ({r['distance_mm']:.3f} mm from its point {r['point']})")
        if len(low) > SUMMARY_ROWS:
            lines.append(f"  ... and {len(low) - SUMMARY_ROWS} more (report 'robust', 'weights')")
    lines.extend(f"note: {n}" for n in report["notes"])
    cv = report.get("crossval")
    if cv and cv["points"]:
        worst = max(cv["points"], key=lambda t: t["statistic"] / t["limit"])
        lines.append(f"cross-validation: each of the {len(cv['points'])} points is predicted by the others "
                     f"(largest test {worst['statistic']:.0f} of its limit {worst['limit']:.0f}, at {worst['label']})")
    nominal = report["verdict"].get("nominal")
    if nominal:
        lines.append(nominal["text"])
    if report["verdict"].get("parts_text"):
        lines.append(report["verdict"]["parts_text"])
    if report["verdict"].get("slip"):
        lines.append("known distance: " + report["verdict"]["slip"])
    lines.append("verdict: " + report["verdict"]["text"])  # the form of `urdfcal assess`
    return lines


def _judgement(j) -> dict:
    """The verdict's word, reason, bound in parts [mm], slip line and chance of being worse than
    nominal (None unless the bound reaches it), for the report."""
    if j is None:
        return {}
    return {"word": j.word, "reason": j.reason,
            "parts_mm": {"noise": j.parts.noise * 1e3, "prior": j.parts.prior * 1e3, "scale": j.parts.scale * 1e3,
                         "slip": j.parts.slip * 1e3},
            "parts_text": j.parts.describe(), "slip": j.slip, "worse_probability": j.worse}
