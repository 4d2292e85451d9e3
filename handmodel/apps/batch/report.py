"""The cohort report: Table 2 pooled over subjects, the lengths table and figure against
Buchholz, and the summary (``report.md``, ``table2.md``, ``lengths.csv``, ...)."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

from ...errors import HandModelError
from ...estimate.result import LINK_NAMES
from ...evaluation.accuracy import DEFINITION_TEXT
from ...hand import anthropometry as anth
from ...names import DIGITS
from ...output import atomic_path, write_atomic
from ...version import __version__
from .publishing import _record
from .spec import COHORT_FILES, RECORD, SUBJECTS_DIR
from .subject import SubjectOutcome, _csv_text, _one_line


# ---------------------------------------------------------------------------- the report
def combine(stats: list[tuple[float, float, int]]) -> tuple[float, float, int]:
    """Mean, SD (population) and count of the union of groups given by (mean, SD, count)."""
    n = sum(k for _, _, k in stats)
    if n == 0:
        return math.nan, math.nan, 0
    mean = sum(m * k for m, _, k in stats if k) / n
    second = sum((s * s + m * m) * k for m, s, k in stats if k) / n
    return mean, math.sqrt(max(second - mean * mean, 0.0)), n


def table2_stats(evaluations: list[dict]) -> dict[str, dict[str, tuple[float, float, int]]]:
    """Per row ("model", "baseline", "oracle") and digit: mean, SD (mm) and frames, pooled
    over all frames of the given evaluation JSON documents (a row missing in one is dropped).
    """
    out = {}
    for row in ("model", "baseline", "oracle"):
        if not evaluations or any(not ev.get(row) for ev in evaluations):
            continue
        out[row] = {
            d: combine([
                (ev[row]["digits"][d]["mean_mm"], ev[row]["digits"][d]["sd_mm"],
                 ev[row]["digits"][d]["n"]) for ev in evaluations
            ])
            for d in DIGITS
        }  # fmt: skip
    return out


def _grand(stats: dict[str, tuple[float, float, int]]) -> tuple[float, float]:
    means = [stats[d][0] for d in DIGITS]
    return sum(means[1:]) / 4, sum(means) / 5


def _cells(stats) -> str:
    return " | ".join(f"{stats[d][0]:.1f} ({stats[d][1]:.1f})" for d in DIGITS)


def table2_text(pooled: dict, per_subject: dict[str, dict], n_frames_note: str = "") -> str:
    """The cohort's Table 2 in Markdown: pooled rows with the paper's, then per subject."""
    from ...evaluation.report import PAPER_TABLE2, ROW_LABELS

    head = "| " + " | ".join(DIGITS) + " | grand mean II-V | grand mean I-V |"
    lines = [
        f"## Pooled over {len(per_subject)} subject(s)",
        "",
        "| hand model " + head,
        "|---|" + "---:|" * (len(DIGITS) + 2),
    ]
    for row, stats in pooled.items():
        g4, g5 = _grand(stats)
        lines.append(f"| {ROW_LABELS[row]} | {_cells(stats)} | {g4:.2f} | {g5:.2f} |")
    for name, row in PAPER_TABLE2.items():
        cells = " | ".join(
            "n/a" if d == "thumb" else f"{row[d][0]:.1f} ({row[d][1]:.1f})" for d in DIGITS
        )
        lines.append(f"| {name} | {cells} | {row['grand']:.1f} | n/a |")
    lines += [
        "",
        "## Per subject",
        "",
        "| subject | hand model " + head,
        "|---|---|" + "---:|" * (len(DIGITS) + 2),
    ]
    for sid, rows in per_subject.items():
        for row, stats in rows.items():
            g4, g5 = _grand(stats)
            lines.append(f"| {sid} | {ROW_LABELS[row]} | {_cells(stats)} | {g4:.2f} | {g5:.2f} |")
    lines += [
        "",
        "Fingertip position prediction error, mean (SD) in mm over all frames of every "
        "evaluated trial (pooled: of every subject); error definition: "
        f"{DEFINITION_TEXT['all_markers']}. Grand means are means of the digit means "
        "(the paper's II-V, and with the thumb)." + (f" {n_frames_note}" if n_frames_note else ""),
    ]
    return "\n".join(lines) + "\n"


def _load_subject(folder: Path) -> tuple[dict, list[dict], list[dict]]:
    """The record, evaluation documents and lengths rows of a finished subject."""
    record = _record(folder)
    if record is None:
        raise HandModelError(f"{folder / RECORD}: missing or unreadable")
    evaluations = [json.loads((folder / name).read_text(encoding="utf-8"))
                   for name in record["evaluations"]]  # fmt: skip
    sid = record["subject"]
    with open(folder / f"{sid}.lengths.csv", encoding="utf-8", newline="") as fh:
        rows = list(csv.DictReader(fh))
    return record, evaluations, rows


def lengths_figure(rows: list[dict], path: Path) -> Path:
    """The cohort's phalanx lengths against hand length, with Buchholz's regression line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 5, figsize=(15, 8.5), sharex=True)
    hls = [float(r["hand_length_m"]) * 1e3 for r in rows] or [186.0]
    lo, hi = min(hls) - 5, max(hls) + 5
    for col, d in enumerate(DIGITS):
        for seg in range(3):
            ax = axes[seg, col]
            name = LINK_NAMES[d][seg + 1]
            coeff = anth.BUCHHOLZ_SEGMENT_COEFFS[d][seg + 1]
            ax.plot([lo, hi], [coeff * lo, coeff * hi], color="#d62728", lw=1.2,
                    label="Buchholz et al. (1992): coefficient x hand length")  # fmt: skip
            mine = [r for r in rows if r["digit"] == d and r["link"] == name]
            for source, marker, face in (("given", "o", None), ("fit", "o", "none")):
                sel = [r for r in mine if r["hand_length_source"] == source]
                if not sel:
                    continue
                x = [float(r["hand_length_m"]) * 1e3 for r in sel]
                y = [float(r["length_m"]) * 1e3 for r in sel]
                err = None
                if all(r["ci95_low_m"] and r["ci95_high_m"] for r in sel):
                    length = [float(r["length_m"]) for r in sel]
                    err = [
                        [(v - float(r["ci95_low_m"])) * 1e3 for v, r in zip(length, sel)],
                        [(float(r["ci95_high_m"]) - v) * 1e3 for v, r in zip(length, sel)],
                    ]
                label = ("fitted, hand length measured" if source == "given"
                         else "fitted, hand length from the fit")  # fmt: skip
                ax.errorbar(x, y, yerr=err, fmt=marker, ms=4, color="#1f77b4",
                            mfc=face or "#1f77b4", capsize=2, lw=0.8, label=label)  # fmt: skip
            ax.set_title(f"{d} {name} (Buchholz {coeff:.3f} x HL)", fontsize=9)
            ax.grid(alpha=0.3)
            if col == 0:
                ax.set_ylabel("length (mm)")
            if seg == 2:
                ax.set_xlabel("hand length (mm)")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=3, fontsize=9, frameon=False)
    n = len({r["subject"] for r in rows})
    fig.suptitle(f"Phalanx lengths of {n} subject(s) against Buchholz et al. (1992)")
    fig.tight_layout(rect=(0, 0.04, 1, 0.97))
    with atomic_path(path, force=True) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    plt.close(fig)
    return path


def _write_if_changed(path: Path, text: str) -> Path:
    """Write ``text`` atomically unless the file holds it already (a rerun touches nothing)."""
    try:
        if path.read_text(encoding="utf-8") == text:
            return path
    except (OSError, UnicodeDecodeError):
        pass
    return write_atomic(path, text, force=True)


def write_cohort_report(out: Path, outcomes: list[SubjectOutcome]) -> tuple[dict, dict]:
    """Table 2, the lengths CSV, the figure, report.md and summary.json of the cohort.

    Built from the subjects' folders (so skipped subjects count as well). Contains no
    timings: the same inputs give the same files.
    """
    per_subject, all_evals, all_rows, failures = {}, [], [], []
    for o in outcomes:
        if o.status == "failed":
            failures.append((o.subject, o.error))
            continue
        try:
            _, evaluations, rows = _load_subject(out / SUBJECTS_DIR / o.subject)
        except (OSError, ValueError, KeyError, HandModelError) as exc:
            failures.append((o.subject, _one_line(f"outputs unreadable ({exc})")))
            continue
        per_subject[o.subject] = table2_stats(evaluations)
        all_evals += evaluations
        all_rows += rows
    pooled = table2_stats(all_evals)
    files: dict[str, Path] = {}
    table = table2_text(pooled, per_subject)
    files["table2"] = _write_if_changed(out / COHORT_FILES["table2"],
                                        "# Table 2 of the cohort\n\n" + table)  # fmt: skip
    lengths_text = _csv_text(all_rows)
    figure = out / COHORT_FILES["figure"]
    unchanged = (
        (out / COHORT_FILES["lengths"]).is_file()
        and figure.is_file()
        and ((out / COHORT_FILES["lengths"]).read_text(encoding="utf-8") == lengths_text)
    )
    files["lengths"] = _write_if_changed(out / COHORT_FILES["lengths"], lengths_text)
    if all_rows:  # the figure of the same lengths is the same figure: not drawn again
        files["figure"] = figure if unchanged else lengths_figure(all_rows, figure)
    n_ok = len(per_subject)
    lines = [
        "# Cohort report",
        "",
        f"{len(outcomes)} subject(s): {n_ok} with outputs, {len(failures)} failed.",
        "",
    ]
    if failures:
        lines += ["## Failed", ""] + [f"- {sid}: {err}" for sid, err in failures] + [""]
    lines += [
        "## Files",
        "",
        f"- per subject: `{SUBJECTS_DIR}/ID/` (parameters, URDF, MJCF, fit table, lengths, "
        "evaluation per trial, record `batch.json`)",
        f"- every length: `{COHORT_FILES['lengths']}`"
        + (f"; figure: `{COHORT_FILES['figure']}`" if "figure" in files else ""),
        "",
        table,
    ]
    files["report"] = _write_if_changed(out / COHORT_FILES["report"], "\n".join(lines))
    summary = {
        "subjects": {
            o.subject: ({"status": "failed", "error": dict(failures)[o.subject]}
                        if o.subject in dict(failures) else {"status": "ok"})
            for o in outcomes
        },
        "pooled_fingertip_error_mm": {
            row: {d: {"mean_mm": m, "sd_mm": s, "n": n} for d, (m, s, n) in stats.items()}
            for row, stats in pooled.items()
        },
        "per_subject_fingertip_error_mm": {
            sid: {row: {d: {"mean_mm": m, "sd_mm": s, "n": n} for d, (m, s, n) in st.items()}
                  for row, st in rows.items()}
            for sid, rows in per_subject.items()
        },
        "handmodel": __version__,
    }  # fmt: skip
    files["summary"] = _write_if_changed(out / COHORT_FILES["summary"],
                                         json.dumps(summary, indent=2) + "\n")  # fmt: skip
    grand = {row: _grand(stats)[1] for row, stats in pooled.items()}
    return files, grand
