"""The ``handmodel`` command: synth, fit, ik, evaluate, view, export, demo.

Every subcommand turns the package's errors into one line on stderr and a non-zero exit
status (2 for bad input, 130 when interrupted).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
import warnings
from pathlib import Path

from . import __version__
from .errors import HandModelError, ModelError, OutputExistsError, TrialWarning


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
        "--rate-hz", type=float, dest="trial_rate_hz",
        help="sampling rate of a file that states none (keypoint CSV without frame times)",
    )


def _load(args, path=None):
    from .formats import load_trial

    path = args.trial if path is None else path
    return load_trial(
        path, markerset=args.markerset, units=args.units, side=args.side,
        rate_hz=getattr(args, "trial_rate_hz", None),
    )


def _load_params(path: Path):
    """HandParameters from a .params.json file or from a URDF written by handmodel."""
    from .parameters import HandParameters
    from .template import parameters_from_urdf

    if not path.exists():
        raise ModelError(f"{path}: no such file")
    if path.suffix.lower() == ".json":
        return HandParameters.load(path)
    if path.suffix.lower() == ".urdf":
        return parameters_from_urdf(path)
    raise ModelError(f"{path}: expected a .urdf or .params.json model, not '{path.suffix}'")


# ---------------------------------------------------------------------------- commands
def cmd_synth(args) -> int:
    from . import synth
    from .synth import GraspSpec, SkinArtefacts

    if args.subjects < 1:
        raise HandModelError("--subjects must be at least 1")
    skin = SkinArtefacts(
        noise_m=args.noise_mm / 1000.0,
        sliding_m_per_rad=0.0 if args.no_sliding else SkinArtefacts.sliding_m_per_rad,
        sliding_sd_m_per_rad=0.0 if args.no_sliding else SkinArtefacts.sliding_sd_m_per_rad,
        compression=0.0 if args.no_sliding else SkinArtefacts.compression,
        gaps=not args.no_gaps,
    )
    spec = GraspSpec(duration_s=args.duration_s, rate_hz=args.rate_hz)
    t0 = time.perf_counter()
    simulate = synth.simulate_study
    if args.simulator == "myohand":
        from .myohand import simulate_study as simulate
    study = simulate(args.subjects, args.seed, args.side, spec, skin, args.calibration)
    out = Path(args.out)
    sims, paths = [], []
    for grasp, cal in study:
        sims.append(grasp)
        paths.append(out / f"{grasp.truth.subject}.{args.format}")
        if cal is not None:
            sims.append(cal)
            paths.append(out / f"{grasp.truth.subject}_cal.{args.format}")
    if not args.force:  # refuse before writing anything
        for p in paths:
            for q in (p, *synth.truth_paths(p)):
                if q.exists():
                    raise OutputExistsError(q)
    for sim, path in zip(sims, paths):
        for written in synth.write_simulated(sim, path, force=args.force):
            print(written)
    print(f"{len(study)} subject(s) in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return 0


def cmd_fit(args) -> int:
    from tqdm import tqdm

    from .fit import FitOptions, fit_trial
    from .output import check_writable, write_atomic
    from .template import render_urdf

    trials = [_load(args, path) for path in args.trial]
    trial = trials[0]
    subject = args.subject or trial.subject or Path(args.trial[0]).stem
    out = Path(args.out)
    params_path, urdf_path = out / f"{subject}.params.json", out / f"{subject}.urdf"
    for p in (params_path, urdf_path):
        check_writable(p, args.force)
    from .scaling import is_sparse, scale_hand

    if is_sparse(trial):  # no joint markers (a glove): scale a hand and place its markers
        scaled = scale_hand(trial, side=args.side, subject=subject)
        urdf = render_urdf(scaled.params)
        scaled.params.save(params_path, force=args.force)
        write_atomic(urdf_path, urdf, force=args.force)
        print(f"subject {subject} ({scaled.params.side} hand), scaled from sparse markers")
        print(scaled.table())
        print(params_path)
        print(urdf_path)
        return 0
    options = FitOptions(method=args.method, seed=args.seed)
    with tqdm(desc=f"fitting {subject}", unit="digit-step", leave=False,
              disable=args.quiet) as bar:  # fmt: skip

        def advance(step: int, total: int) -> None:
            bar.total = total
            bar.update(step - bar.n)

        result = fit_trial(trials, subject=subject, side=args.side, options=options,
                           progress=advance)  # fmt: skip
    urdf = render_urdf(result.params)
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
        print(f"warning: {w}", file=sys.stderr)
    print(params_path)
    print(urdf_path)
    return 0


def cmd_evaluate(args) -> int:
    from . import synth
    from .evaluation import evaluate
    from .output import check_writable, write_atomic

    params = _load_params(Path(args.model))
    trial = _load(args)
    if args.json:
        check_writable(args.json, args.force)
    truth = synth.load_truth(args.trial)
    ev = evaluate(
        trial,
        params,
        args.hand_length,
        args.hand_breadth,
        truth=None if truth is None else truth[0],
        trial_name=Path(args.trial).name,
    )
    size = ev.baseline_size
    print(f"subject {ev.subject}, trial {ev.trial}: fingertip error, mean (SD) mm")
    print(ev.table())
    print(f"baseline hand size {size['how']}: length {size['hand_length_m'] * 1e3:.1f} mm, "
          f"breadth {size['hand_breadth_m'] * 1e3:.1f} mm")  # fmt: skip
    if truth is None:
        print("no truth file beside the trial: no oracle row")
    if ev.clipped_frames:
        clipped = ", ".join(f"{k} {v}" for k, v in ev.clipped_frames.items())
        print(f"frames clipped to joint limits: {clipped}", file=sys.stderr)
    if args.json:
        print(write_atomic(args.json, ev.to_json(), force=args.force))
    return 0


def cmd_ik(args) -> int:
    import numpy as np

    from .ik import OUTPUT_FORMATS, IKOptions, solve, write_ik
    from .output import check_writable

    if args.output.suffix.lower() not in OUTPUT_FORMATS:
        raise HandModelError(f"{args.output}: the output must end in "
                             f"{', '.join(OUTPUT_FORMATS)}")  # fmt: skip
    check_writable(args.output, args.force)
    params = _load_params(Path(args.model))
    trial = _load(args)
    post = solve(trial, params, options=IKOptions(max_iterations=args.max_iterations))
    bad = int((~post.converged).sum())
    if bad:
        print(f"warning: the IK did not converge in {bad} of {trial.n_frames} frames "
              "(flagged in the output)", file=sys.stderr)  # fmt: skip
    print(f"{trial.n_frames} frames, median marker residual "
          f"{float(np.nanmedian(post.residuals_m)) * 1e3:.2f} mm")  # fmt: skip
    print(write_ik(post, trial.rate_hz, args.output, force=args.force))
    return 0


def cmd_view(args) -> int:
    from . import viewer
    from .evaluation import evaluate
    from .model import HandModel
    from .study import viewer_data

    if args.html:
        from .output import check_writable

        check_writable(args.html, args.force)
    params = _load_params(Path(args.model))
    trial = _load(args)
    ev = evaluate(trial, params, trial_name=Path(args.trial).name)
    data = viewer_data(trial, ev)
    if not args.baseline:  # no ghost hand, no ghost posture
        data = dataclasses.replace(data, baseline_q=None)
    model = HandModel.from_parameters(params)
    baseline = HandModel.from_parameters(ev.baseline_params) if args.baseline else None
    if args.html:
        print(viewer.write_html(model, data, args.html, baseline_model=baseline, force=args.force))
        return 0
    vis = viewer.serve(model, data, open_browser=not args.no_browser, baseline_model=baseline)
    sys.stdout.flush()
    try:
        while True:
            time.sleep(0.5)
    except KeyboardInterrupt:
        return 0
    finally:
        viewer.close(vis)


def cmd_export(args) -> int:
    from .export import export_mjcf, export_urdf
    from .parameters import HandParameters

    if args.params:
        params = _load_params(Path(args.params))
    elif args.hand_length is not None and args.hand_breadth is not None:
        params = HandParameters.from_buchholz(
            args.hand_length, args.hand_breadth, side=args.side or "right", subject=args.subject
        )
    else:
        raise HandModelError("give --params FILE, or --hand-length and --hand-breadth (metres)")
    fmt = args.format or ("mjcf" if str(args.output).endswith(".xml") else "urdf")
    writer = export_mjcf if fmt == "mjcf" else export_urdf
    print(writer(params, args.output, force=args.force))
    return 0


def cmd_demo(args) -> int:
    from .report import table2_markdown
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


# ---------------------------------------------------------------------------- parser
def build_parser() -> argparse.ArgumentParser:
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
    p.add_argument("--calibration", action="store_true",
                   help="also write ID_cal.<format>: each joint level flexing alone")  # fmt: skip
    p.add_argument("--simulator", choices=("ours", "myohand"), default="ours",
                   help="ours (default) or MyoHand, the anatomical hand of myo-sim "
                   "(pip install handmodel[myohand])")  # fmt: skip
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
    p.add_argument("--subject", help="subject id (default: the file name)")
    p.add_argument("--method", choices=("refined", "esm"), default="refined")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--force", action="store_true", help="overwrite existing files")
    _add_trial_options(p)
    p.set_defaults(func=cmd_fit)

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
    p.add_argument("--max-iterations", type=int, default=30,
                   help="Gauss-Newton iterations per frame at most (default 30)")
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
    p.add_argument("--force", action="store_true", help="overwrite the HTML file")
    _add_trial_options(p)
    p.set_defaults(func=cmd_view)

    p = sub.add_parser("export", help="write a hand as URDF or MuJoCo MJCF",
                       description="Write a hand model: from a parameters file (--params) or "
                       "scaled from hand length and breadth by the Buchholz "
                       "regression.")  # fmt: skip
    p.add_argument("-o", "--output", required=True, type=Path)
    p.add_argument("--params", type=Path, help="a .params.json (or handmodel .urdf)")
    p.add_argument("--hand-length", type=float, help="metres, e.g. 0.19")
    p.add_argument("--hand-breadth", type=float, help="metres, e.g. 0.085")
    p.add_argument("--side", choices=("right", "left"))
    p.add_argument("--subject", default="buchholz")
    p.add_argument("--format", choices=("urdf", "mjcf"), help="default: from the file suffix")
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
    return parser


_show_warning = warnings.showwarning


def _one_line_warning(message, category, *args, **kwargs) -> None:
    """A trial warning as one line on stderr (no source line); others as Python shows them."""
    if issubclass(category, TrialWarning):
        print(f"handmodel: warning: {message}", file=sys.stderr)
    else:
        _show_warning(message, category, *args, **kwargs)


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    warnings.showwarning = _one_line_warning
    try:
        return int(args.func(args) or 0)
    except HandModelError as exc:
        print(f"handmodel {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"handmodel {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader went away (`handmodel ... | head`): stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    except OSError as exc:  # a folder we cannot write, a full disk
        print(f"handmodel {args.command}: error: {exc.strerror or exc}: {exc.filename or ''}",
              file=sys.stderr)  # fmt: skip
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
