"""The ``handmodel`` command: synth, fit, ik, evaluate, view, export, demo.

Every subcommand turns the package's errors into one line on stderr and a non-zero exit
status (2 for bad input, 130 when interrupted).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import re
import signal
import sys
import time
import warnings
from pathlib import Path

from ..errors import HandModelError, ModelError, ParameterError
from ..version import __version__
from .ranges import check_ranges


def _add_trial_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--markerset",
        help="built-in marker set (mediapipe, keypoints, dfki-glove) or a TOML file mapping "
        "the lab's marker labels",
    )
    p.add_argument("--units", choices=("m", "mm", "cm"), help="override the file's units")
    p.add_argument(
        "--side", choices=("right", "left"), help="default: from the file or the markers"
    )
    p.add_argument(
        "--rate-hz",
        type=float,
        dest="trial_rate_hz",
        help="sampling rate of a file that states none (keypoint CSV without frame times)",
    )


def _load(args, path=None):
    from ..trials.formats import load_trial

    path = args.trial if path is None else path
    return load_trial(
        path,
        markerset=args.markerset,
        units=args.units,
        side=args.side,
        rate_hz=getattr(args, "trial_rate_hz", None),
    )


def _load_params(path: Path):
    """HandParameters from a .params.json file, or from a URDF written by handmodel.

    Returns:
        The parameters and, for a URDF, its text (checked to agree with them).
    """
    from ..hand.parameters import HandParameters
    from ..hand.template import load_model_urdf

    if not path.exists():
        raise ModelError(f"{path}: no such file")
    if path.suffix.lower() == ".json":
        return HandParameters.load(path), None
    if path.suffix.lower() == ".urdf":
        return load_model_urdf(path)
    raise ModelError(f"{path}: expected a .urdf or .params.json model, not '{path.suffix}'")


def _warn(args, message: str) -> None:
    print(f"handmodel {args.command}: warning: {_one_line(message)}", file=sys.stderr)


def _subject_id(args, trial, path: Path) -> str:
    """The subject id: --subject (refused if invalid), else the file's (sanitized, told)."""
    from .. import ids

    if args.subject is not None:
        return ids.check(args.subject)
    raw, where = (trial.subject, "read from") if trial.subject else (path.stem, "the name of")
    sid = ids.sanitize(raw)
    if sid != raw:
        _warn(args, f"the subject id {ids.shown(raw)} ({where} {path}) is not a valid id; "
                    f"using {sid!r} (give --subject to choose)")  # fmt: skip
    return sid


def _marker_side(trial) -> str | None:
    from ..errors import HandModelError as _E
    from ..estimate.result import infer_side

    try:
        return infer_side(trial)
    except _E:
        return None


def _check_side(args, trial, params, path: Path) -> None:
    """A trial meets a model: the sides must agree (refused when they do not)."""
    if args.side is not None and args.side != params.side:
        raise HandModelError(
            f"--side {args.side} but the model {args.model} is a {params.side} hand"
        )
    if trial.side is not None and trial.side != params.side:
        raise HandModelError(
            f"{path} is a {trial.side} hand but the model {args.model} is a {params.side} hand"
        )
    looks = _marker_side(trial)
    if looks is not None and looks != params.side:
        message = (f"the markers of {path} look like a {looks} hand but the model {args.model} "
                   f"is a {params.side} hand")  # fmt: skip
        if args.side is None and trial.side is None:
            raise HandModelError(message + " (give --side to insist)")
        _warn(args, message)


def _check_model(args, trial, params, path: Path):
    """A trial meets a model: the sides (:func:`_check_side`), then the rest (apps.checks)."""
    from .checks import model_meets_trial

    _check_side(args, trial, params, path)
    return model_meets_trial(trial, params, f"the model {args.model}")


def _check_sides_agree(args, trials, paths) -> None:
    sides = {}
    for t, p in zip(trials, paths):
        sides.setdefault(args.side or t.side or _marker_side(t), []).append(str(p))
    sides.pop(None, None)
    if len(sides) > 1:
        shown = "; ".join(f"{s}: {', '.join(ps)}" for s, ps in sorted(sides.items()))
        raise HandModelError(f"the trials are not all of one hand ({shown}); fit each side alone")
    if args.side is not None:  # --side overrides the files, not the markers
        for t, p in zip(trials, paths):
            looks = _marker_side(t)
            if looks is not None and looks != args.side:
                _warn(args, f"the markers of {p} look like a {looks} hand, not {args.side}")


# ---------------------------------------------------------------------------- commands
def cmd_synth(args) -> int:
    from ..output import check_outputs, output_set
    from ..simulate import synth
    from ..simulate.studies import simulate_study as simulate
    from ..simulate.synth import GraspSpec, SkinArtefacts

    out = Path(args.out)
    ids = [f"S{i + 1:02d}" for i in range(args.subjects)]
    stems = [sid for sid in ids] + ([f"{sid}_cal" for sid in ids] if args.calibration else [])
    planned = [out / f"{stem}.{args.format}" for stem in stems]
    check_outputs([q for p in planned for q in (p, *synth.truth_paths(p))], out, args.force)
    skin = SkinArtefacts(
        noise_m=args.noise_mm / 1000.0,
        sliding_m_per_rad=0.0 if args.no_sliding else SkinArtefacts.sliding_m_per_rad,
        sliding_sd_m_per_rad=0.0 if args.no_sliding else SkinArtefacts.sliding_sd_m_per_rad,
        compression=0.0 if args.no_sliding else SkinArtefacts.compression,
        gaps=not args.no_gaps,
        shaft_sliding_m_per_rad=0.0 if args.no_sliding else SkinArtefacts.shaft_sliding_m_per_rad,
        shaft_sliding_sd_m_per_rad=0.0
        if args.no_sliding
        else SkinArtefacts.shaft_sliding_sd_m_per_rad,
        placement_sd_m=args.placement_sd_mm / 1000.0,
    )
    spec = GraspSpec(duration_s=args.duration_s, rate_hz=args.rate_hz)
    t0 = time.perf_counter()
    study = simulate(args.subjects, args.seed, args.side, spec, skin, bool(args.calibration),
                     args.simulator, args.markerset, args.calibration == "spread")  # fmt: skip
    sims, paths = [], []
    for grasp, cal in study:
        sims.append(grasp)
        paths.append(out / f"{grasp.truth.subject}.{args.format}")
        if cal is not None:
            sims.append(cal)
            paths.append(out / f"{grasp.truth.subject}_cal.{args.format}")
    written = []
    with output_set(args.force):
        for sim, path in zip(sims, paths):
            written += synth.write_simulated(sim, path, force=args.force)
    for path in written:
        print(path)
    print(f"{len(study)} subject(s) in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return 0


def cmd_fit(args) -> int:
    from tqdm import tqdm

    from ..estimate.fit import fit_trial
    from ..estimate.result import FitOptions
    from ..hand.template import render_urdf
    from ..output import check_outputs, output_set, write_atomic

    out = Path(args.out)
    if args.subject is not None:  # refused before any file is read
        from .. import ids

        ids.check(args.subject)
    trials = [_load(args, path) for path in args.trial]
    _check_sides_agree(args, trials, args.trial)
    trial = trials[0]
    subject = _subject_id(args, trial, Path(args.trial[0]))
    params_path, urdf_path = out / f"{subject}.params.json", out / f"{subject}.urdf"
    check_outputs((params_path, urdf_path), out, args.force)
    from ..estimate.scaling import is_sparse

    if is_sparse(trial):  # no joint markers (a glove): scale a hand and place its markers
        from .scaling import fit_sparse

        return fit_sparse(args, trial, subject, params_path, urdf_path)
    from ..estimate.uncertainty import REPLICATES
    from ..hand.placements import load_placements

    boot = REPLICATES if args.bootstrap is None else args.bootstrap
    placements = () if args.placements is None else load_placements(args.placements)
    options = FitOptions(method=args.method, seed=args.seed, bootstrap=boot, placements=placements,
                         keypoint_bias_sd=args.keypoint_bias_sd,
                         trials_repeat=args.repeated_trials)  # fmt: skip
    with tqdm(desc=f"fitting {subject}", unit="step", leave=False,
              disable=args.quiet) as bar:  # fmt: skip

        def advance(step: int, total: int) -> None:
            bar.total = total
            bar.update(step - bar.n)

        try:
            result = fit_trial(trials, subject=subject, side=args.side, options=options,
                               progress=advance)  # fmt: skip
        except ParameterError as exc:  # say which files gave an impossible hand
            names = ", ".join(str(p) for p in args.trial)
            raise HandModelError(f"{names}: the fitted hand is impossible ({exc}); check the "
                                 "marker labels, the units and the side") from None  # fmt: skip
    urdf = render_urdf(result.params)
    with output_set(args.force):
        result.params.save(params_path, force=args.force)
        write_atomic(urdf_path, urdf, force=args.force)
    print(f"subject {subject} ({result.params.side} hand), method {result.method}, "
          f"{result.seconds:.1f} s")  # fmt: skip
    print(result.table())
    if result.esm is not None:
        print("paper's ESM (method='esm') for comparison:")
        for d, fit in result.esm.digits.items():
            print(
                f"  {d:<7} "
                + "  ".join(f"{lk.name} {lk.length_m * 1e3:.2f}" for lk in fit.links[1:])
            )
    for w in result.warnings:
        _warn(args, w)
    print(params_path)
    print(urdf_path)
    return 0


def cmd_plan(args) -> int:
    from .planning import run_plan

    noise = None if args.noise_mm is None else args.noise_mm / 1000.0
    return run_plan(args.markerset, args.motion, args.placements, args.simulator, args.subjects,
                    args.seed, args.json, args.force, noise)  # fmt: skip


def cmd_evaluate(args) -> int:
    from ..evaluation.accuracy import evaluable, evaluate
    from ..output import check_outputs, output_set, write_atomic
    from ..simulate import synth

    if args.json:
        check_outputs([args.json], force=args.force)
    params, _ = _load_params(Path(args.model))
    trial = _load(args)
    _check_side(args, trial, params, args.trial)
    lacking = evaluable(trial, Path(args.trial).name)  # none: one sentence, no table of nan
    trial = _check_model(args, trial, params, args.trial)  # kind of points, labels, order
    truth = synth.load_truth(args.trial, arrays=False)  # the true hand only
    ev = evaluate(
        trial,
        params,
        args.hand_length,
        args.hand_breadth,
        truth=None if truth is None else truth[0],
        trial_name=Path(args.trial).name,
        keep_postures=False,  # the table and the JSON need no posture: bounded memory
    )
    size = ev.baseline_size
    print(f"subject {ev.subject}, trial {ev.trial}: fingertip error, mean (SD) mm")
    print(ev.table())
    print(f"baseline hand size {size['how']}: length {size['hand_length_m'] * 1e3:.1f} mm, "
          f"breadth {size['hand_breadth_m'] * 1e3:.1f} mm")  # fmt: skip
    if truth is None:
        print("no truth file beside the trial: no oracle row")
    if lacking:
        _warn(args, lacking)
    if ev.clipped_frames:
        clipped = ", ".join(f"{k} {v}" for k, v in ev.clipped_frames.items())
        print(f"frames clipped to joint limits: {clipped}", file=sys.stderr)
    if args.json:
        with output_set(args.force):
            write_atomic(args.json, ev.to_json(), force=args.force)
        print(args.json)
    return 0


def cmd_ik(args) -> int:
    import numpy as np

    from ..motion.coupling import with_coupling_prior
    from ..motion.ik import IKOptions, solve
    from ..motion.motionfile import OUTPUT_FORMATS, write_ik
    from ..output import check_writable
    from .checks import far_markers, screened

    if args.output.suffix.lower() not in OUTPUT_FORMATS:
        raise HandModelError(f"{args.output}: the output must end in "
                             f"{', '.join(OUTPUT_FORMATS)}")  # fmt: skip
    check_writable(args.output, args.force)
    params, _ = _load_params(Path(args.model))
    trial = _check_model(args, _load(args), params, args.trial)
    trial = screened(trial, lambda w: _warn(args, w))  # outliers dropped and told
    its = args.max_iterations
    options = IKOptions() if its is None else IKOptions(max_iterations=its)
    if args.coupling == "auto":  # fingers the markers leave unseparated get the stated prior
        options, note = with_coupling_prior(options, params, trial.labels)
        if note:
            _warn(args, note + " (--coupling none: no prior)")
    post = solve(trial, params, options=options)
    for w in far_markers(post):  # a swapped label the order checks let through
        _warn(args, w)
    bad = int((~post.converged).sum())
    if bad:
        print(f"warning: the IK did not converge in {bad} of {trial.n_frames} frames "
              "(flagged in the output)", file=sys.stderr)  # fmt: skip
    print(f"{trial.n_frames} frames, median marker residual "
          f"{float(np.nanmedian(post.residuals_m)) * 1e3:.2f} mm")  # fmt: skip
    at_limit = ", ".join(f"{j} {post.clipped[j]}" for j in post.joint_names if post.clipped.get(j))
    print(f"frames at a joint limit (of {trial.n_frames}): {at_limit or 'none'}")
    print(write_ik(post, trial.rate_hz, args.output, force=args.force))
    return 0


def cmd_view(args) -> int:
    from . import viewer
    from .meshcat_server import LOOPBACK, check_port
    from .study import trial_view

    if args.html:
        from ..output import check_outputs

        check_outputs([args.html], force=args.force)
        if args.host != LOOPBACK or args.port is not None:
            raise HandModelError("--host and --port are for the live viewer, not --html")
    elif args.port not in (None, 0):  # a busy port is found before any work (and again later)
        check_port(args.host, args.port)
    params, urdf = _load_params(Path(args.model))
    trial = _check_model(args, _load(args), params, args.trial)
    model, data, baseline = trial_view(trial, params, urdf, Path(args.trial), args.baseline)
    if args.html:
        from ..output import output_set

        with output_set(args.force):
            viewer.write_html(model, data, args.html, baseline_model=baseline, force=args.force)
        print(args.html)
        return 0
    if args.host != LOOPBACK:
        _warn(args, f"serving on {args.host}, not {LOOPBACK}: anyone who can reach this "
                    "address can see the trial")  # fmt: skip
    port = _DEFAULT_VIEW_PORT if args.port is None else args.port
    vis = viewer.serve(model, data, open_browser=not args.no_browser, baseline_model=baseline,
                       host=args.host, port=port)  # fmt: skip
    sys.stdout.flush()
    try:
        while True:
            time.sleep(0.5)
    except KeyboardInterrupt:
        return 0  # Ctrl-C, SIGTERM and SIGHUP are the ways to stop a live viewer
    finally:
        viewer.close(vis)


def cmd_export(args) -> int:
    from ..export import mjcf, osim, ros, urdf
    from ..hand.parameters import HandParameters
    from ..output import check_outputs, output_set

    if args.params:
        given = [f"--{n.replace('_', '-')}" for n in ("side", "subject", "hand_length",
                 "hand_breadth") if getattr(args, n) is not None]  # fmt: skip
        if given:
            raise HandModelError(f"{', '.join(given)} cannot be combined with --params (the "
                                 "parameters file says the hand)")  # fmt: skip
    fmt = args.format or {".xml": "mjcf", ".osim": "osim"}.get(args.output.suffix.lower(), "urdf")
    check_outputs([args.output / "package.xml" if fmt == "ros" else args.output], force=args.force)
    if args.params:
        params, _ = _load_params(Path(args.params))
    elif args.hand_length is not None and args.hand_breadth is not None:
        subject = "buchholz" if args.subject is None else args.subject
        if args.subject is not None:
            from .. import ids

            ids.check(subject)
        params = HandParameters.from_buchholz(
            args.hand_length, args.hand_breadth, side=args.side or "right", subject=subject
        )
    else:
        raise HandModelError("give --params FILE, or --hand-length and --hand-breadth (metres)")
    writer = {"mjcf": mjcf.export_mjcf, "osim": osim.export_osim, "ros": ros.export_ros_package,
              "urdf": urdf.export_urdf}[fmt]  # fmt: skip
    with output_set(args.force):
        writer(params, args.output, force=args.force, visuals=args.visuals)
    print(args.output)
    return 0


def cmd_demo(args) -> int:
    from ..evaluation.report import table2_markdown
    from .study import run_demo

    result = run_demo(args.out, args.subjects, args.seed, force=args.force,
                      viewer=not args.no_viewer, progress=not args.quiet)  # fmt: skip
    print(table2_markdown([r.evaluation for r in result.subjects]))
    s = result.summary
    rms = s["phalanx_length_rms_mm"]
    print(f"phalanx length RMS error vs truth: {rms['default']:.2f} mm ({s['method']})"
          + (f", {rms['esm']:.2f} mm (paper's ESM)" if "esm" in rms else ""))  # fmt: skip
    g = s["fingertip_grand_mean_mm"]
    print(f"fingertip grand mean: model {g['model']:.2f} mm, SANTOS {g['baseline']:.2f} mm, "
          f"oracle {g['oracle']:.2f} mm "
          f"(model/oracle {s['model_to_oracle_ratio']:.2f})")  # fmt: skip
    print(f"fit {s['fit_seconds_per_subject']:.1f} s per subject; demo {result.seconds:.1f} s")
    print("files:")
    for sub in result.subjects:
        for path in sub.files.values():
            print(f"  {path}")
    for path in result.files.values():
        print(f"  {path}")
    return 0


def cmd_batch(args) -> int:
    from ..estimate.result import FitOptions
    from ..trials.markerset import builtin_markerset
    from .batch import BatchSettings, run_batch

    if args.max_iterations < 5:  # CMA-ES generations of the fit
        raise HandModelError(f"--max-iterations must be at least 5 for batch's fit, not "
                             f"{args.max_iterations}")  # fmt: skip
    if getattr(args, "trial_rate_hz", None) is not None:
        raise HandModelError("--rate-hz is not taken by batch: a cohort's trial files must "
                             "state their rate")  # fmt: skip
    if args.markerset is not None and not Path(args.markerset).is_file():
        builtin_markerset(args.markerset)  # an unknown name is refused before any subject

    options = FitOptions(method=args.method, seed=args.seed, max_iterations=args.max_iterations,
                         bootstrap=args.bootstrap)  # fmt: skip
    result = run_batch(args.source, args.out, BatchSettings(options, viewer=args.viewer),
                       workers=args.workers, scheduler=args.scheduler, force=args.force,
                       progress=not args.quiet, side=args.side, markerset=args.markerset,
                       units=args.units)  # fmt: skip
    n, failed = len(result.outcomes), result.failed
    print(f"{n} subject(s): {result.count('done')} fitted, {result.count('skipped')} unchanged "
          f"(skipped), {len(failed)} failed; {result.seconds:.1f} s ({result.runner})")  # fmt: skip
    if result.pooled:
        print("pooled fingertip error, grand mean I-V: "
              + ", ".join(f"{k} {v:.2f} mm" for k, v in result.pooled.items()))  # fmt: skip
    for path in result.files.values():
        print(path)
    for o in result.outcomes:  # each subject's warnings, not only inside its fit.txt
        for note in getattr(o, "notes", ()):
            print(f"handmodel batch: {o.subject}: warning: {_one_line(note)}", file=sys.stderr)
    for o in failed:
        print(f"handmodel batch: {o.subject}: {o.error}", file=sys.stderr)
    if failed:
        print(f"handmodel batch: {len(failed)} of {n} subject(s) failed "
              f"(see {result.files['report']})", file=sys.stderr)  # fmt: skip
        return 1
    return 0


# ---------------------------------------------------------------------------- defaults
_DEFAULT_VIEW_PORT = 7000


# ---------------------------------------------------------------------------- parser
def build_parser() -> argparse.ArgumentParser:
    from ..estimate.result import FitOptions

    parser = argparse.ArgumentParser(
        prog="handmodel",
        description="Subject-specific 25-DOF hand models (URDF) from motion capture of dorsal "
        "skin markers. Units: metres and radians in every file.",
    )
    parser.add_argument("--version", action="version", version=f"handmodel {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("synth", help="simulate subjects grasping a ball (trial + truth files)",
                       description="Simulate the paper's ball grasp for a cohort. Writes per "
                       "subject DIR/ID.trc (or .c3d), ID.truth.json (the true hand) and "
                       "ID.truth.npz (true joint angles and centres).")  # fmt: skip
    p.add_argument("--out", required=True, type=Path, help="output folder")
    p.add_argument("--subjects", type=int, default=5)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--format", choices=("trc", "c3d"), default="trc")
    p.add_argument("--noise-mm", type=float, default=0.3, help="marker noise SD (mm)")
    p.add_argument("--side", choices=("right", "left"), default="right")
    p.add_argument("--duration-s", type=float, default=6.0)
    p.add_argument("--rate-hz", type=float, default=60.0)
    p.add_argument("--no-sliding", action="store_true", help="no skin sliding or compression")
    p.add_argument("--no-gaps", action="store_true", help="no occlusion gaps")
    p.add_argument("--placement-sd-mm", type=float, default=0.0,
                   help="each joint marker off its joint by a draw of this SD along the digit, "
                   "per subject (ours only; default 0; the fit's prior states 1.5)")  # fmt: skip
    p.add_argument("--calibration", nargs="?", const="levels", choices=("levels", "spread"),
                   help="also write ID_cal.<format>: each joint level flexing alone; 'spread': "
                   "then the fingers spread and the thumb circles its CMC (what lets the cluster "
                   "protocol place the CMC)")  # fmt: skip
    p.add_argument("--simulator", choices=("ours", "myohand"), default="ours",
                   help="ours (default) or MyoHand, the anatomical hand of myo-sim "
                   "(pip install handmodel[myohand])")  # fmt: skip
    p.add_argument("--markerset", choices=("paper", "shaft", "cluster"), default="paper",
                   help="paper (default): the paper's 21 skin markers; shaft: plus one marker on "
                   "the dorsal shaft of every metacarpal and phalanx (40); cluster: plus a rigid "
                   "triad on every phalanx and the thumb's metacarpal and a marker on each "
                   "finger metacarpal (70)")  # fmt: skip
    p.add_argument("--force", action="store_true", help="overwrite existing files")
    p.set_defaults(func=cmd_synth)

    p = sub.add_parser("fit", help="estimate a subject's hand from a trial",
                       description="Fit link lengths, joint centres and marker depths (the "
                       "paper's ESM cost, CMA-ES, plus the refined skin model) to one or more "
                       "trials of one subject (.c3d, .trc or .csv; e.g. a grasp and a "
                       "calibration motion). Writes DIR/ID.params.json and DIR/ID.urdf and "
                       "prints a per-link table.")  # fmt: skip
    p.add_argument("trial", type=Path, nargs="+", help="trial file(s) of one subject")
    p.add_argument("--out", required=True, type=Path, help="output folder")
    p.add_argument("--subject", help="subject id: letters, digits, '-', '_', '.' (default: the "
                   "file's, else the file name)")  # fmt: skip
    p.add_argument("--method", choices=("refined", "esm"), default="refined")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--bootstrap", type=int, metavar="N",
                   help="block-bootstrap replicates for the 95%% interval of every length "
                   "with every source of uncertainty (default 200; 0: none)")  # fmt: skip
    p.add_argument("--placements", type=Path, metavar="FILE", help="TOML of measured marker "
                   "placements (offset along the digit, SD; docs/method.md)")  # fmt: skip
    p.add_argument("--keypoint-bias-sd", type=float, default=0.0, metavar="F", help="keypoint "
                   "fit: stated SD of a detector's length bias, e.g. 0.04")  # fmt: skip
    p.add_argument("--repeated-trials", action="store_true", help="the trials repeat one "
                   "motion: their spread beyond frame noise widens every interval (not for a "
                   "grasp with its calibration motion)")  # fmt: skip
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--force", action="store_true", help="overwrite existing files")
    _add_trial_options(p)
    p.set_defaults(func=cmd_fit)

    p = sub.add_parser("plan", help="expected interval of every link for a protocol",
                       description="Before a session: simulate subjects of the anthropometric "
                       "population on both simulators with a protocol (marker set, motion, "
                       "measured placements), fit each with its default intervals and print "
                       "per link the median 95 % half-width and what it rests on.")  # fmt: skip
    p.add_argument("--markerset", default="paper",
                   choices=("paper", "keypoints", "shaft", "cluster"),
                   help="the paper's 21 skin markers, keypoints (3 mm noise), shaft (plus one "
                   "on every bone's shaft) or cluster (plus a triad on every phalanx)")  # fmt: skip
    p.add_argument("--motion", choices=("grasp", "grasp+calibration", "grasp+spread"),
                   default="grasp+calibration",
                   help="grasp+spread: the calibration ends with the fingers spreading and the "
                   "thumb circling its CMC (synth --calibration spread)")  # fmt: skip
    p.add_argument("--placements", type=Path, metavar="FILE", help="a placements file: its SDs")
    p.add_argument("--simulator", choices=("ours", "myohand", "both"), default="both")
    p.add_argument("--noise-mm", type=float, metavar="SD",
                   help="your camera system's noise per coordinate, mm (default 0.3; keypoints "
                   "3): the simulated markers' (keypoints') white noise")  # fmt: skip
    p.add_argument("--subjects", type=int, help="simulated subjects per simulator (10)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--json", type=Path, help="write the plan as JSON here")
    p.add_argument("--force", action="store_true", help="overwrite the JSON file")
    p.set_defaults(func=cmd_plan)

    p = sub.add_parser("evaluate", help="fingertip prediction error vs SANTOS and the oracle",
                       description="Predict the fingertips of a trial with a fitted model "
                       "(URDF written by handmodel, or its .params.json) and compare with the "
                       "measured markers, per digit, against the Buchholz/SANTOS baseline and, "
                       "when a truth file sits beside the trial, the oracle. Prints the table; "
                       "--json writes it.")  # fmt: skip
    p.add_argument("trial", type=Path)
    p.add_argument("--model", required=True, type=Path, help="SUBJECT.urdf or .params.json")
    p.add_argument("--hand-length", type=float, help="measured hand length (m) for the baseline")
    p.add_argument("--hand-breadth", type=float, help="measured hand breadth (m)")
    p.add_argument("--json", type=Path, help="write the evaluation as JSON here")
    p.add_argument("--force", action="store_true", help="overwrite the JSON file")
    _add_trial_options(p)
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("ik", help="joint angles per frame by inverse kinematics",
                       description="Pose a hand (URDF written by handmodel, or its "
                       ".params.json) in every frame of a trial: the palm pose and the 25 joint "
                       "angles by robust weighted least squares on the hand's markers, the joint "
                       "limits as bounds. Writes OpenSim .mot (degrees), .csv or .npz (SI, with "
                       "palm pose, per-marker residuals and a convergence flag).")  # fmt: skip
    p.add_argument("trial", type=Path)
    p.add_argument("--model", required=True, type=Path, help="SUBJECT.urdf or .params.json")
    p.add_argument("-o", "--output", required=True, type=Path, help="FILE.mot, .csv or .npz")
    p.add_argument("--force", action="store_true", help="overwrite the output")
    p.add_argument(
        "--max-iterations",
        type=int,
        default=None,
        help="iterations per frame at most (default: IKOptions.max_iterations)",
    )
    p.add_argument("--coupling", choices=("auto", "none"), default="auto",
                   help="auto (default): a finger with fewer than 3 markers gets the published "
                   "DIP = 2/3 PIP coupling (a warning names it); none: no prior")  # fmt: skip
    _add_trial_options(p)
    p.set_defaults(func=cmd_ik)

    p = sub.add_parser("view", help="measured vs predicted fingertips in the browser",
                       description="Show the hand, posed through the trial, with measured "
                       "markers and predicted fingertips, in meshcat: a live server on "
                       "127.0.0.1 (until Ctrl-C), or --html FILE, a standalone page.")  # fmt: skip
    p.add_argument("trial", type=Path)
    p.add_argument("--model", required=True, type=Path, help="SUBJECT.urdf or .params.json")
    p.add_argument("--html", type=Path, help="write a standalone HTML page instead of serving")
    p.add_argument("--no-browser", action="store_true", help="do not open a browser")
    p.add_argument("--baseline", action="store_true", help="also draw the Buchholz hand")
    p.add_argument(
        "--host",
        default="127.0.0.1",
        help="address to serve on (default 127.0.0.1, this machine only)",
    )
    p.add_argument("--port", type=int,
                   help=f"TCP port (default {_DEFAULT_VIEW_PORT}; 0: any free port). A busy "
                   "port is an error")  # fmt: skip
    p.add_argument("--force", action="store_true", help="overwrite the HTML file")
    _add_trial_options(p)
    p.set_defaults(func=cmd_view)

    p = sub.add_parser("export", help="write a hand as URDF, MJCF, OpenSim or a ROS 2 package",
                       description="Write a hand model, from a parameters file (--params) or "
                       "scaled by the Buchholz regression, with its bone meshes beside it "
                       "(<id>_meshes/; --visuals capsules: none).")  # fmt: skip
    p.add_argument("-o", "--output", required=True, type=Path)
    p.add_argument("--params", type=Path, help="a .params.json (or handmodel .urdf)")
    p.add_argument("--hand-length", type=float, help="metres, e.g. 0.19")
    p.add_argument("--hand-breadth", type=float, help="metres, e.g. 0.085")
    p.add_argument("--side", choices=("right", "left"))
    p.add_argument("--subject", help="subject id stored in the model (default: buchholz)")
    p.add_argument("--format", choices=("urdf", "mjcf", "osim", "ros"), help="ros: -o is a folder")
    p.add_argument("--visuals", choices=("bones", "capsules"), default="bones")
    p.add_argument("--force", action="store_true", help="overwrite the output")
    p.set_defaults(func=cmd_export)

    p = sub.add_parser("demo", help="the paper's experiment on simulated subjects, end to end",
                       description="Simulate five subjects grasping a 50 mm ball, fit, export "
                       "URDF/MJCF/parameters, evaluate against SANTOS and the oracle, write "
                       "the Table 2 reproduction and a viewer page per subject.")  # fmt: skip
    p.add_argument("--out", type=Path, default=Path("out/demo"))
    p.add_argument("--subjects", type=int, default=5)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-viewer", action="store_true", help="skip the viewer pages")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument("--force", action="store_true", help="overwrite existing outputs")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("batch", help="fit and evaluate a cohort, in parallel, resumable",
                       description="Fit and evaluate every subject of a cohort: a folder (one "
                       "subfolder, or one file-name prefix before '_', per subject; ID.truth."
                       "json beside a simulated trial gives the oracle) or a manifest (.csv or "
                       ".toml: subject, trials, side, markerset, units, hand_length_m, "
                       "hand_breadth_m). Writes DIR/subjects/ID/ per subject (what fit and "
                       "evaluate write) and the cohort's report.md, table2.md, lengths.csv, "
                       "lengths_vs_buchholz.png and summary.json. A subject whose inputs and "
                       "settings are unchanged is skipped; a failed subject is reported and "
                       "the exit status is 1.")  # fmt: skip
    p.add_argument("source", type=Path, help="cohort folder or manifest (.csv, .toml)")
    p.add_argument("--out", required=True, type=Path, help="output folder")
    p.add_argument("--workers", type=int, help="local worker processes (default: the cores)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on a Dask cluster, e.g. tcp://10.0.0.5:8786 (needs "
                   "handmodel[cluster]; workers must see the files)")  # fmt: skip
    p.add_argument("--method", choices=("refined", "esm"), default="refined")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-iterations", type=int, default=FitOptions.max_iterations,
                   help="CMA-ES generations per run (default %(default)s; fewer is faster "
                   "and less exact)")  # fmt: skip
    p.add_argument("--bootstrap", type=int, default=0, metavar="N",
                   help="block-bootstrap replicates for 95 %% intervals on every length "
                   "(default 0: none; `fit` takes 30 for markers, 200 for keypoints)")  # fmt: skip
    p.add_argument("--viewer", action="store_true", help="also write a viewer page per subject")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--force", action="store_true",
                   help="redo every subject; write into a folder batch did not make")  # fmt: skip
    _add_trial_options(p)
    p.set_defaults(func=cmd_batch)
    return parser


class _Signal(KeyboardInterrupt):
    """SIGTERM or SIGHUP, raised like Ctrl-C so that every cleanup runs."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


_CONTROL = re.compile(r"[\x00-\x1f\x7f-\x9f\u2028\u2029]+")


def _one_line(message: object, limit: int = 600) -> str:
    """A message on one line: control characters and line breaks become spaces, cut."""
    text = " ".join(_CONTROL.sub(" ", str(message)).split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


@contextlib.contextmanager
def _signals(state: dict):
    """SIGINT, SIGTERM and SIGHUP raise KeyboardInterrupt (SIGTERM/SIGHUP as _Signal); one
    ignored when the command starts (nohup's SIGHUP) stays ignored."""
    from ..output import signal_handlers

    def on_signal(signum, frame):
        state.setdefault("signal", signum)
        raise KeyboardInterrupt if signum == signal.SIGINT else _Signal(signum)

    with signal_handlers((signal.SIGINT, signal.SIGTERM, signal.SIGHUP), on_signal):
        yield


def _show_warning(command: str):
    shown: set[str] = set()  # each distinct warning once

    def show(message, category, filename, lineno, file=None, line=None):
        text = f"handmodel {command}: warning: {_one_line(message)}"
        if text not in shown and not shown.add(text):
            print(text, file=sys.stderr)

    return show


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit status.

    0 on success, 2 for bad input or an impossible output, 130 when interrupted by Ctrl-C
    (128 + the signal for SIGTERM and SIGHUP); every error is one line on stderr.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    state: dict = {}
    name = args.command

    from .. import output

    placed = output.COMMITTED[:]

    def interrupted() -> int:
        signum = state.get("signal", signal.SIGINT)
        # a command whose one output set is in place has finished its work (batch places a
        # set per subject: an interruption between them stops the run, 130, resumable)
        if name != "batch" and output.COMMITTED != placed and not output._ACTIVE:
            print(f"handmodel {name}: interrupted after its outputs were written (they are "
                  "complete)", file=sys.stderr)  # fmt: skip
            return 0
        print(f"handmodel {name}: interrupted", file=sys.stderr)
        return 128 + int(signum)

    try:
        with _signals(state), warnings.catch_warnings():
            for category in (DeprecationWarning, PendingDeprecationWarning, FutureWarning):
                warnings.simplefilter("ignore", category)  # libraries' notes to developers
            warnings.showwarning = _show_warning(name)
            check_ranges(args)
            return int(args.func(args) or 0)
    except KeyboardInterrupt:
        return interrupted()
    except HandModelError as exc:
        if state.get("signal"):  # a library turned the interruption into an error
            return interrupted()
        print(f"handmodel {name}: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # the reader went away (`handmodel ... | head`): stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    except OSError as exc:  # a folder we cannot write, a full disk
        if state.get("signal"):
            return interrupted()
        what = exc.strerror or type(exc).__name__
        where = f": {exc.filename}" if exc.filename else ""
        print(f"handmodel {name}: error: {_one_line(what + where)}", file=sys.stderr)
        return 2
    except Exception as exc:  # a bug or a library's surprise: still one line, no traceback
        if state.get("signal"):
            return interrupted()
        if os.environ.get("HANDMODEL_DEBUG"):
            raise
        print(f"handmodel {name}: error: unexpected {type(exc).__name__}: {_one_line(exc)} "
              "(set HANDMODEL_DEBUG=1 for a traceback)", file=sys.stderr)  # fmt: skip
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
