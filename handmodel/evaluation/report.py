"""Reports: the paper's Table 2 as Markdown and its figures (matplotlib), length tables."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..hand.parameters import HandParameters
from ..names import DIGITS, FINGERS
from ..output import atomic_path, write_atomic
from .accuracy import DEFINITION_TEXT, Evaluation

# The paper's Table 2 (Yang et al.), mean (SD) mm, digits II-V.
PAPER_TABLE2 = {
    "proposed (ESM), paper": {
        "index": (2.2, 2.5), "middle": (3.6, 3.2), "ring": (3.1, 2.8), "little": (1.8, 1.5),
        "grand": 2.7,
    },
    "SANTOS (Buchholz), paper": {
        "index": (5.4, 3.2), "middle": (6.3, 3.7), "ring": (5.7, 1.5), "little": (5.9, 1.3),
        "grand": 5.8,
    },
}  # fmt: skip
ROW_LABELS = {
    "model": "fitted model (ours)",
    "baseline": "SANTOS / Buchholz (ours)",
    "oracle": "oracle: true hand",
}


def pooled(evaluations: list[Evaluation], row: str) -> dict[str, tuple[float, float, int]]:
    """Per digit mean and SD (mm) over all frames of all subjects, and the frame count."""
    out = {}
    for k, d in enumerate(DIGITS):
        errs = []
        for ev in evaluations:
            s = getattr(ev, row)
            if s is None:
                return {}
            e = s.error_mm[:, k]
            errs.append(e[np.isfinite(e)])
        e = np.concatenate(errs)
        out[d] = (float(e.mean()), float(e.std()), int(e.size))
    return out


def table2_markdown(evaluations: list[Evaluation], title: str = "") -> str:
    """Table 2 of the paper, our thumb added, with the paper's own rows beside ours."""
    digits = DIGITS
    head = (
        "| hand model | " + " | ".join(d for d in digits) + " | grand mean II-V | grand mean I-V |"
    )
    sep = "|---|" + "---:|" * (len(digits) + 2)
    lines = [title, "", head, sep] if title else [head, sep]
    for row in ("model", "baseline", "oracle"):
        stats = pooled(evaluations, row)
        if not stats:
            continue
        means = [stats[d][0] for d in digits]
        cells = " | ".join(f"{stats[d][0]:.1f} ({stats[d][1]:.1f})" for d in digits)
        lines.append(
            f"| {ROW_LABELS[row]} | {cells} | {np.mean(means[1:]):.2f} | {np.mean(means):.2f} |"
        )
    for name, row in PAPER_TABLE2.items():
        cells = " | ".join(
            "n/a" if d == "thumb" else f"{row[d][0]:.1f} ({row[d][1]:.1f})" for d in digits
        )
        lines.append(f"| {name} | {cells} | {row['grand']:.1f} | n/a |")
    lines += [
        "",
        "Fingertip position prediction error, mean (SD) in mm over all frames of all subjects; "
        f"error definition: {DEFINITION_TEXT['all_markers']}.",
        "Grand means are means of the digit means (the paper's II-V, and with our thumb).",
    ]
    return "\n".join(lines) + "\n"


def _save_figure(fig, path: Path, force: bool) -> Path:
    with atomic_path(path, force=force) as tmp:
        fig.savefig(tmp, dpi=120, bbox_inches="tight", format=path.suffix.lstrip(".") or "png")
    return path


def table2_figure(evaluations: list[Evaluation], path: str | Path, force: bool = False) -> Path:
    """Bar chart: per-digit mean with SD bars for the fitted model, SANTOS and the oracle."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    stats_by_row = {r: pooled(evaluations, r) for r in ("model", "baseline", "oracle")}
    rows = [r for r, stats in stats_by_row.items() if stats]
    colours = {"model": "#1f77b4", "baseline": "#d62728", "oracle": "#7f7f7f"}
    x = np.arange(len(DIGITS))
    width = 0.8 / (len(rows) + 1)
    fig, ax = plt.subplots(figsize=(8, 4))
    for i, row in enumerate(rows):
        stats = stats_by_row[row]
        ax.bar(x + i * width, [stats[d][0] for d in DIGITS], width,
               yerr=[stats[d][1] for d in DIGITS], capsize=3, label=ROW_LABELS[row],
               color=colours[row])  # fmt: skip
    paper = PAPER_TABLE2["proposed (ESM), paper"]
    ax.scatter(x[1:] + len(rows) * width, [paper[d][0] for d in FINGERS], marker="D",
               color="black", zorder=3, label="paper: proposed model")  # fmt: skip
    ax.set_xticks(x + width * (len(rows) - 1) / 2, DIGITS)
    ax.set_ylabel("fingertip error (mm)")
    ax.set_title(f"Fingertip prediction error, {len(evaluations)} simulated subjects (ball grasp)")
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    out = _save_figure(fig, Path(path), force)
    plt.close(fig)
    return out


def error_over_time_figure(evaluation: Evaluation, rate_hz: float, path: str | Path,
                           force: bool = False) -> Path:  # fmt: skip
    """Fingertip error over the trial's frames for one subject, model and baseline."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.5), sharey=True)
    t = np.arange(evaluation.model.error_mm.shape[0]) / rate_hz
    for ax, summary in zip(axes, (evaluation.model, evaluation.baseline)):
        for k, d in enumerate(DIGITS):
            ax.plot(t, summary.error_mm[:, k], label=d, lw=1)
        ax.set_title(f"{ROW_LABELS[summary.name]}")
        ax.set_xlabel("time (s)")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("fingertip error (mm)")
    axes[1].legend(fontsize=8)
    fig.suptitle(f"Fingertip error over the trial, subject {evaluation.subject}")
    out = _save_figure(fig, Path(path), force)
    plt.close(fig)
    return out


def write_markdown(text: str, path: str | Path, force: bool = False) -> Path:
    return write_atomic(path, text, force=force)


def lengths_markdown(hands: dict[str, HandParameters]) -> str:
    """Every link length of one or more hands with its 95 % interval, as a Markdown table.

    Args:
        hands: column title -> fitted hand (intervals from ``links_ci95_m`` when present).
    """
    from ..estimate.result import LINK_NAMES

    head = "| digit | link | " + " | ".join(f"{name} mm (95 % CI)" for name in hands) + " |"
    lines = [head, "|---|---|" + "---:|" * len(hands)]
    for d in DIGITS:
        for i, link in enumerate(LINK_NAMES[d]):
            cells = []
            for p in hands.values():
                length = p.digit(d).links_m[i] * 1e3
                ci = p.digit(d).links_ci95_m
                cells.append(
                    f"{length:.2f}"
                    + ("" if ci is None else f" ({ci[i][0] * 1e3:.2f}-{ci[i][1] * 1e3:.2f})")
                )
            lines.append(f"| {d} | {link} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
