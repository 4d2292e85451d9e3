"""The ``handmodel`` command's commands: one ``cmd_<name>(args) -> int`` per subcommand
(:mod:`handmodel.apps.cli` parses the arguments, runs one, and turns its errors into one line),
with the checks on trials and models they share.
"""

from __future__ import annotations

import re
import sys
import time
from pathlib import Path

from ..errors import HandModelError, ModelError, ParameterError

DEFAULT_VIEW_PORT = 7000
"""The live viewer's port when ``view --port`` is not given."""

_CONTROL = re.compile(r"[\x00-\x1f\x7f-\x9f\u2028\u2029]+")


def one_line(message: object, limit: int = 600) -> str:
    """A message on one line: control characters and line breaks become spaces, cut."""
    text = " ".join(_CONTROL.sub(" ", str(message)).split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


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
    print(f"handmodel {args.command}: warning: {one_line(message)}", file=sys.stderr)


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
    port = DEFAULT_VIEW_PORT if args.port is None else args.port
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
            print(f"handmodel batch: {o.subject}: warning: {one_line(note)}", file=sys.stderr)
    for o in failed:
        print(f"handmodel batch: {o.subject}: {o.error}", file=sys.stderr)
    if failed:
        print(f"handmodel batch: {len(failed)} of {n} subject(s) failed "
              f"(see {result.files['report']})", file=sys.stderr)  # fmt: skip
        return 1
    return 0
