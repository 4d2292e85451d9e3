#!/usr/bin/env python3
"""Summarize a mutmut run (``make mutation``) into docs/results/mutation.md.

Writes: docs/results/mutation.md (``make mutation``) and mutation.json beside it (the table's
counts and scores: the README's mutation row); ``--from-md`` writes the JSON from ``--out``'s
table alone (run once when it was introduced). Another sample goes to its own pair of files,
e.g. ``--out docs/results/mutation_seed5.md`` (and mutation_seed5.json).

Usage: python benchmarks/mutation_report.py [--out docs/results/mutation.md] MODULE [MODULE ...]
       python benchmarks/mutation_report.py --sample N --seed S --names MODULE [MODULE ...]
       python benchmarks/mutation_report.py --sample N --seed S MODULE [MODULE ...]

Reads mutmut's per-file results under ``mutants/`` and writes, per module, the mutants
generated, checked, killed and surviving, the score (killed / (checked - equivalent)) and every
survivor with its one-line change; equivalent mutants (no behaviour can tell them apart) are
listed in ``EQUIVALENT`` below with a one-line reason each (mutant names change when their
function changes: review them after each run).

With ``--sample N --seed S`` the score is a sampled estimate: per module a fixed random sample
of N mutant names (numpy's generator seeded with S and the module's name, drawn from the
sorted names), and only those are counted, with a 95 % Wilson interval. ``--names`` generates
the mutants (mutmut's own generator, no tests run) and prints the sample, one name a line, for
``mutmut run <names>`` (``make mutation MUTATION_SAMPLE=N MUTATION_SEED=S``).
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import platform
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MUTMUT = Path(sys.executable).parent / "mutmut"
KILLED = {1, 3, -11, -9, 36, -24, 24, 152, 255}  # test failure, crash, or timeout
STATUS = {0: "survived", 33: "no tests", 34: "skipped", 35: "suspicious", 37: "type error"}

NOTES = "<!-- notes: kept by benchmarks/mutation_report.py -->"
# mutant name -> why no test can kill it (filled in after reviewing a run's survivors)
_EMPTY = "numpy's mean and SD of an empty array are NaN too (with a RuntimeWarning)"
_UTF8 = "equivalent where the locale's encoding is UTF-8 (this machine and CI)"
_FLOAT = "without dtype=float: cos, sin and products give floats for any numeric input"
EQUIVALENT: dict[str, str] = {
    # fit
    "handmodel.estimate.markerfit.x__thumb_rest_rpy__mutmut_53": "z_palm reaches joint_bends only through "
    "_palm_side's unit(z - (z . a) a): any positive multiple of (0, 0, 1) gives the same bends",
    # landmarks, posture, formats, synth
    "handmodel.hand.landmarks.x_centres_from_markers__mutmut_6": "depths enter only as depths * n "
    "and depths + compression * bend with float64 arrays: int, bool, list or float32 depths "
    "give the same float64 values",
    "handmodel.hand.landmarks.x_unit__mutmut_10": "einsum subscripts in upper case: the same "
    "contraction",
    "handmodel.motion.posture.x__thumb_angles__mutmut_124": "when no frame's step lowers its residual, "
    "q is left as it was, so every later iteration repeats the same rejected step: the same q",
    "handmodel.motion.posture.x__thumb_initial__mutmut_11": "einsum subscripts in upper case: the same "
    "contraction",
    "handmodel.motion.posture.x__thumb_initial__mutmut_57": "axis=+1 of a (T, 3) array is axis=-1",
    "handmodel.simulate.synth.x_lab_drift__mutmut_36": "t is the trial's 1-D time axis (both callers; "
    "ang[:, k] needs it): stacking 1-D arrays on axis +1 is axis -1",
    "handmodel.simulate.synth.x_measured__mutmut_26": "numpy's Generator.choice takes replace=None as "
    "False: the same draws (checked for 200 seeds)",
    "handmodel.trials.markercsv.x__rate_from_times__mutmut_40": "unreachable: with every step > 0 the "
    "times increase strictly, so the span is > 0 (the reader needs two rows first)",
    "handmodel.trials.markercsv.x__rate_from_times__mutmut_39": "in that branch some step is <= 0 (a "
    "span <= 0 needs one), so steps <= 1 and steps <= 0 both hold somewhere",
    "handmodel.trials.trc.x_write_trc__mutmut_55": "'.6F' differs from '.6f' only for inf and nan; "
    "the time i / rate_hz is finite except for rates below ~1e-300 Hz, whose inf no reader "
    "accepts in either case",
    "handmodel.simulate.synth.x_sample_subject__mutmut_136": "1 - e has the law of 1 + e for a centred "
    "normal e: the same population of subjects (as x_sample_subject__mutmut_110)",
    "handmodel.simulate.synth.x_keypoint_trial__mutmut_63": "MarkerSet.resolve matches a built-in's name "
    "case-insensitively (unless the working directory holds a file of exactly that name)",
    "handmodel.simulate.synth.x_keypoint_trial__mutmut_32": "einsum subscripts in upper case: the same "
    "contraction",
    # end of landmarks, posture, formats, synth
    # template, evaluation, parameters, kinematics
    "handmodel.hand.kinematics.x_rpy_matrix__mutmut_3": _FLOAT,
    "handmodel.hand.kinematics.x_rpy_matrix__mutmut_5": _FLOAT,
    "handmodel.hand.kinematics.x_digit_fk__mutmut_4": _FLOAT,
    "handmodel.hand.kinematics.x_digit_fk__mutmut_6": _FLOAT,
    "handmodel.hand.kinematics.x_digit_fk__mutmut_33": "base_in_palm_m is a validated tuple of floats",
    "handmodel.hand.kinematics.x_digit_fk__mutmut_35": "base_in_palm_m is a validated tuple of floats",
    "handmodel.hand.kinematics.x_digit_fk__mutmut_51": "q / s equals q * s for the only sides, s = +-1",
    "handmodel.hand.kinematics.x_digit_fk__mutmut_63": "tip_in_distal_m is a tuple of floats (a sqrt, "
    "0.0 and the validated tip height)",
    "handmodel.evaluation.accuracy.x__summary__mutmut_30": _EMPTY,
    "handmodel.evaluation.accuracy.x__summary__mutmut_33": _EMPTY,
    "handmodel.evaluation.accuracy.x_evaluate_hand__mutmut_18": "MarkerTrial copies its positions only "
    "when copy is true: None is false like False, the same shared slice",
    "handmodel.hand.parameters.xǁHandParametersǁload__mutmut_4": _UTF8,
    "handmodel.hand.parameters.xǁHandParametersǁload__mutmut_32": "a ParameterError reads 'field: "
    "message', so split(': ', 1) has two parts and [+1] is [-1]",
    "handmodel.hand.template.x__read_urdf__mutmut_7": _UTF8,
    "handmodel.hand.template.x__read_urdf__mutmut_9": "'UTF-8' and 'utf-8' name the same codec",
    "handmodel.hand.template.x__embedded_parameters__mutmut_20": "unreachable: from_dict turns every "
    "KeyError, TypeError and ValueError of a JSON document into a ParameterError, caught above",
    "handmodel.hand.template.x__format_numbers__mutmut_5": "no element of the template has a numeric "
    "and a non-numeric attribute: stopping at a non-numeric one skips no number",
    "handmodel.hand.template.x_check_urdf__mutmut_11": "the rendered URDF's name is shown only if "
    "render_urdf's own text does not parse or has a non-numeric number, which it never has",
    # end of template, evaluation, parameters, kinematics
    "handmodel.motion.motionfile.x_ik_table__mutmut_33": "numpy's astype(None) is astype(float64)",
    "handmodel.hand.markermodel.xǁMarkerKinematicsǁdigit_positions__mutmut_3": "jacobian=None is "
    "falsy like False: the same branches",
    "handmodel.simulate.synth.x_sample_subject__mutmut_110": "1 - e has the law of 1 + e for a centred "
    "normal e: the same population of subjects",
    "handmodel.motion.posture.x__thumb_initial__mutmut_119": "axis=+1 of a (T, 3) array is axis=-1",
    "handmodel.hand.landmarks.x__kabsch__mutmut_33": "einsum subscripts in upper case: the same "
    "contraction",
    "handmodel.trials.trc.x__add_trc_row__mutmut_36": "unreachable: with sep None, split() drops "
    "empty fields, so a row that fits is its own fields or is padded with empty ones",
    "handmodel.simulate.myohand.placement.x__lift__mutmut_8": "< or <= a float window: a vertex exactly on its edge "
    "(measure zero) only",
    # markermodel, ik, myohand
    "handmodel.hand.markermodel.x_frame_positions_in_palm__mutmut_3": "each configuration goes "
    "through HandModel.frame_in_palm, whose as_q converts it with dtype=float",
    "handmodel.hand.markermodel.xǁMarkerKinematicsǁpositions__mutmut_24": "evaluate() converts "
    "every digit's angles with np.asarray(q, dtype=float) before any arithmetic",
    "handmodel.hand.markermodel.xǁ_Groupǁ__init____mutmut_45": "DigitParameters stores lengths_m "
    "as a tuple of Python floats (parameters._vec): the array is float64 anyway",
    "handmodel.hand.markermodel.xǁ_Groupǁ__init____mutmut_94": "MarkerPlacement.__post_init__ "
    "stores blend and the skin terms as Python floats: the table is float64 anyway",
    "handmodel.motion.ik.x_solve__mutmut_106": "the chunk bounds memory only: any chunk of whole "
    "streams gives every frame the same solution (test_chunks_of_whole_streams_give_the_same_"
    "solution); max(2, .) and max(1, .) differ only for streams over IK_CHUNK_FRAMES / 2 frames",
    "handmodel.simulate.myohand.trials.x__grasp__mutmut_86": "> or >= 1 - 1e-9: the grip profile (clipped "
    "min-jerk ramps, exactly 1 on the plateau) equals that float only at measure-zero times",
    "handmodel.hand.markermodel.x_chain_fk__mutmut_23": "DigitParameters stores base_in_palm_m as "
    "a tuple of Python floats",
    "handmodel.simulate.myohand.placement.x__markers_world__mutmut_105": "einsum subscripts in upper case: the "
    "same contraction",
    "handmodel.simulate.myohand.model.x__quat_mul__mutmut_15": "its one call passes myo-sim's trapezium "
    "quaternion, the identity: x1 = 0, and 0 / w2 = 0 * w2 (w2 a nonzero float cosine)",
    # seed 3
    "handmodel.evaluation.accuracy.x_evaluate_hand__mutmut_42": "estimate_posture (ik.solve) always "
    "returns a converged array and the first block always runs, so the count becomes "
    "('' or 0) + n, the same int as from None (the 'is not None' branches are always taken)",
    "handmodel.hand.markermodel.xǁMarkerKinematicsǁpositions__mutmut_34": "performance only: "
    "evaluate's default also computes the Jacobians, which positions discards (the markers "
    "do not depend on them)",
    "handmodel.hand.template.x_render_urdf__mutmut_2": "xacro.process_file writes nothing to "
    "stdout (its messages go to stderr, still redirected), and print() with sys.stdout None "
    "writes nothing either: the same text and the same silence",
    "handmodel.estimate.result.xǁFitResultǁtable__mutmut_20": "every digit has 4 links (LINK_NAMES), and "
    "zip stops at them: a fifth NaN interval is never read",
    "handmodel.estimate.markerfit.xǁ_DigitCostǁsubset__mutmut_7": "with n == max_frames the rows are "
    "linspace(0, n - 1, n) = 0..n-1 exactly (step 1.0): the same frames; the subset's valid "
    "mask is never read (only the full cost's is)",
    "handmodel.hand.markermodel.xǁ_Groupǁ_fk__mutmut_8": "evaluate always passes q as (n, G, T) and "
    "base is (3, G, 1): (T,) and (G, T) both broadcast with (G, 1) to (G, T)",
    "handmodel.hand.landmarks.x_to_frame__mutmut_24": "einsum subscripts in upper case: the same "
    "contraction",
    "handmodel.simulate.synth.x__closest_approach__mutmut_34": "tips is (201, 3): axis +1 is axis -1",
    "handmodel.simulate.synth.x__simulate_markers__mutmut_159": "MarkerTrial's source defaults to None",
    # seed 4 (judged after the run, from the mutant alone)
    "handmodel.motion.ik.x__rodrigues__mutmut_6": "w is (T, 3) (its one caller passes dx[:, 3:6], "
    "and [:, None, None] needs 2-D): axis +1 is axis -1",
    "handmodel.hand.markermodel.xǁMarkerKinematicsǁpositions__mutmut_22": "evaluate() converts "
    "every digit's angles with np.asarray(q, dtype=float) before any arithmetic (as _24)",
    "handmodel.motion.posture.x__finger_angles__mutmut_68": "hinge's p and q are rows of local[:, k], "
    "(T, 3): axis +1 is axis -1",
    "handmodel.estimate.markerfit.x__fit_digit__mutmut_168": "_DigitCost.lengths reads x only when centres is "
    "None; here the centres are passed",
}


# Survivors that are not equivalent (some input tells them apart) but that no test here kills;
# counted as survived, listed in the report with their reason.
LEFT: dict[str, str] = {
    "handmodel.motion.ik.x_solve__mutmut_228": "< or <= between the retry's cost and the first "
    "solve's: differs only on a bitwise tie of two different unconverged solutions; the ties "
    "found were the same solution",
    "handmodel.simulate.myohand.placement.x_place_markers__mutmut_158": "< or <= 2 mm: differs only for a WRIST "
    "marker exactly 0.002 m from its nearest bone vertex",
    "handmodel.hand.landmarks.x_flexion_axis__mutmut_63": "< or <= 0: differs only for a thumb plane "
    "normal exactly perpendicular to its reference axis",
    "handmodel.simulate.synth.x_sample_subject__mutmut_90": "1 - e for 1 + e: the same population but "
    "other subjects for a seed; no source fixes which",
    "handmodel.motion.posture.xǁPostureǁfrom_ik__mutmut_72": ">= or > hi - 1e-9: differs only for an "
    "angle exactly 1e-9 rad inside its upper limit",
    "handmodel.hand.template.x_marker_frames__mutmut_8": "< or <= 1e-15: differs only for an offset "
    "of exactly 1e-15 m",
    "handmodel.simulate.myohand.placement.x__rotation_angle__mutmut_14": "no lower clip: differs only where "
    "rounding takes (trace - 1) / 2 below -1, at a half turn",
}


def _generate() -> None:
    """Generate mutmut's mutants under ``mutants/`` (no tests run), as ``mutmut run`` does."""
    import contextlib

    from mutmut import __main__ as mm

    os.chdir(ROOT)
    with contextlib.redirect_stdout(sys.stderr):  # stdout carries the names
        mm.makedirs(Path("mutants"), exist_ok=True)
        mm.copy_src_dir()
        mm.copy_also_copy_files()
        mm.setup_source_paths()
        mm.create_mutants(1)


def _meta(module: str) -> dict | None:
    meta = ROOT / "mutants" / "handmodel" / f"{module.replace('.', '/')}.py.meta"
    return json.loads(meta.read_text())["exit_code_by_key"] if meta.exists() else None


def sample_names(module: str, n: int, seed: int) -> list[str]:
    """A fixed random sample of ``n`` mutant names of a module (all of them if fewer)."""
    names = sorted(_meta(module) or {})
    if n >= len(names):
        return names
    import numpy as np

    rng = np.random.default_rng([seed, *module.encode()])
    return sorted(names[i] for i in rng.choice(len(names), size=n, replace=False))


def wilson(k: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """95 % Wilson score interval of a binomial proportion k / n."""
    if n == 0:
        return (math.nan, math.nan)
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return (max(0.0, centre - half), min(1.0, centre + half))


def _diff(name: str) -> str:
    """The changed line of a mutant, as ``-old`` / ``+new``."""
    out = subprocess.run([str(MUTMUT), "show", name], cwd=ROOT, capture_output=True, text=True)
    lines = [
        ln.strip()
        for ln in out.stdout.splitlines()
        if ln.startswith(("-", "+")) and not ln.startswith(("---", "+++"))
    ]
    return " / ".join(f"`{ln}`" for ln in lines[:2]) or "(no diff)"


def _score(killed: int, denom: int) -> str:
    if not denom:
        return "-"
    lo, hi = wilson(killed, denom)
    return f"{100 * killed / denom:.1f} % ({100 * lo:.1f}-{100 * hi:.1f})"


COUNTS = ("n", "sampled", "checked", "killed", "survived", "equivalent", "other")


def score_record(counts: dict) -> dict:
    """A table row as JSON: the counts, the score and its 95 % Wilson interval (fractions)."""
    denom = counts["checked"] - counts["equivalent"]
    rec = dict(counts)
    if denom:
        lo, hi = wilson(counts["killed"], denom)
        rec.update(score=counts["killed"] / denom, ci95_low=lo, ci95_high=hi)
    return rec


def records_from_markdown(text: str) -> dict:
    """The module rows and the total of a mutation.md table, as score_record gives them."""
    modules, total = {}, None
    for line in text.splitlines():
        cells = [c.strip().strip("*") for c in line.strip().strip("|").split("|")]
        if len(cells) != 9 or not all(c.isdigit() for c in cells[1:8]):
            continue
        rec = score_record(dict(zip(COUNTS, map(int, cells[1:8]))))
        if cells[0] == "total":
            total = rec
        else:
            modules[cells[0]] = rec
    return {"modules": modules, "total": total}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("modules", nargs="*")
    ap.add_argument("--out", type=Path, default=ROOT / "docs/results/mutation.md")
    ap.add_argument("--sample", type=int, default=0, help="mutants sampled per module (0: all)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the sample")
    ap.add_argument("--names", action="store_true", help="generate, print the sample, exit")
    ap.add_argument("--commit", help="the commit the mutants were made from (default: HEAD)")
    ap.add_argument("--from-md", action="store_true", help="only write the JSON from --out")
    args = ap.parse_args()
    json_path = args.out.with_suffix(".json")
    if not args.modules and not args.from_md:
        ap.error("name the modules mutated (or --from-md)")
    if args.from_md:
        data = {"source": f"{args.out.name} (--from-md)"}
        data |= records_from_markdown(args.out.read_text(encoding="utf-8"))
        json_path.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
        print(f"wrote {json_path}")
        return 0
    if args.names:
        _generate()
        for module in args.modules:
            names = sample_names(module, args.sample, args.seed) if args.sample else []
            print("\n".join(names or [f"handmodel.{module}.*"]))
        return 0
    head = ["git", "rev-parse", "--short", "HEAD"]
    commit = args.commit or subprocess.run(head, cwd=ROOT, capture_output=True, text=True).stdout
    commit = commit.strip()
    version = subprocess.run([str(MUTMUT), "--version"], capture_output=True, text=True).stdout
    rows, survivors, records = [], [], {}
    totals = dict.fromkeys(
        ("n", "sampled", "checked", "killed", "survived", "equivalent", "other"), 0
    )
    for module in args.modules:
        meta = ROOT / "mutants" / "handmodel" / f"{module.replace('.', '/')}.py.meta"
        if not meta.exists():
            rows.append(f"| {module} | not run | | | | | | |")
            continue
        codes = json.loads(meta.read_text())["exit_code_by_key"]
        n_all = len(codes)
        if args.sample:
            codes = {k: codes[k] for k in sample_names(module, args.sample, args.seed)}
        checked = {k: v for k, v in codes.items() if v is not None}
        killed = sum(v in KILLED for v in checked.values())
        surv = sorted(k for k, v in checked.items() if v == 0)
        equivalent = [k for k in surv if k in EQUIVALENT]
        other = len(checked) - killed - len(surv)
        denom = len(checked) - len(equivalent)
        score = _score(killed, denom)
        rows.append(
            f"| {module} | {n_all} | {len(codes)} | {len(checked)} | {killed} | {len(surv)} "
            f"| {len(equivalent)} | {other} | {score} |"
        )
        counts = (n_all, len(codes), len(checked), killed, len(surv), len(equivalent), other)
        records[module] = score_record(dict(zip(COUNTS, counts)))
        for key, value in zip(COUNTS, counts):
            totals[key] += value
        survivors += [(module, k) for k in surv]
    denom = totals["checked"] - totals["equivalent"]
    score = _score(totals["killed"], denom)
    if args.sample:
        sampling = (
            f"**A sampled estimate**: per module a seeded random sample of {args.sample} mutants "
            f"(seed {args.seed}; `benchmarks/mutation_report.py --sample {args.sample} --seed "
            f"{args.seed} --names` lists them), not the whole set; the interval is the 95 % "
            "Wilson score interval of the binomial proportion killed / (checked - equivalent)."
        )
    else:
        sampling = "Every mutant generated was offered to the run (no sample)."
    today = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    text = [
        "# Mutation testing",
        "",
        f"Run {today} on commit `{commit}` with {version.strip()} (`make mutation`), on "
        f"{platform.machine()}, {os.cpu_count()} cores shared with "
        f"other jobs, Python {platform.python_version()}. Test subset: pyproject "
        "`[tool.mutmut]` (the fitter's tests only for fit.py's mutants).",
        "",
        sampling,
        "",
        "| module | mutants | sampled | checked | killed | survived | equivalent | other "
        "| score (95 % interval) |",
        "|---|---|---|---|---|---|---|---|---|",
        *rows,
        f"| **total** | {totals['n']} | {totals['sampled']} | {totals['checked']} "
        f"| {totals['killed']} | {totals['survived']} | {totals['equivalent']} "
        f"| {totals['other']} | **{score}** |",
        "",
        "Score = killed / (checked - equivalent); *mutants* = all mutmut generates for the "
        "module; *other* = no covering test, skipped or suspicious (counted as not killed); "
        "mutants not checked (time ran out) are not counted.",
        "",
        "## Survivors",
        "",
    ]
    for _module, key in survivors:
        reason = EQUIVALENT.get(key)
        tag = f" — equivalent: {reason}" if reason else ""
        if not reason and key in LEFT:
            tag = f" — left: {LEFT[key]}"
        text.append(f"- `{key}`: {_diff(key)}{tag}")
    notes = ""  # the hand-written part of the file (below NOTES) is kept across runs
    if args.out.exists() and NOTES in args.out.read_text(encoding="utf-8"):
        notes = args.out.read_text(encoding="utf-8").split(NOTES, 1)[1]
    text += ["", NOTES + notes.rstrip("\n")]
    args.out.write_text("\n".join(text) + "\n", encoding="utf-8")
    data = {"commit": commit, "sample": args.sample, "seed": args.seed, "modules": records}
    data["total"] = score_record(totals)
    json_path.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
    print(f"wrote {args.out} and {json_path}: score {score} over {denom} mutants")
    return 0


if __name__ == "__main__":
    sys.exit(main())
