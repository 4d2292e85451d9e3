"""Fitting a subject's hand: :func:`fit_trial` screens a trial for outlier frames, thins a
long one to the frame budget, and hands it to the marker fit (:mod:`handmodel.estimate.markerfit`,
the paper's ESM and the refined skin model) or, for joint-centre keypoints, the keypoint fit
(:mod:`handmodel.estimate.keypointfit`); with ``options.bootstrap`` it adds 95 % intervals to every
length (:mod:`handmodel.estimate.bootstrap`)."""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable

import numpy as np

from ..errors import FitError
from ..names import DIGITS, WRIST_MARKER
from ..trials.markers import MarkerTrial
from ..trials.outliers import screened_fit
from .clusterfit import ClusterFit, cluster_variances, with_cluster_lengths
from .keypointfit import fit_keypoints
from .markerfit import combine_trials, fit_markers, thin_frames
from .plausibility import plausible_fit
from .result import FitOptions, FitResult
from .shaftfit import with_shaft_markers
from .uncertainty import (
    LinkUncertainty,
    attach,
    combine,
    keypoint_uncertainty,
    marker_uncertainty,
)


def _with_note(result: FitResult, note: str) -> FitResult:
    esm = None if result.esm is None else _with_note(result.esm, note)
    return dataclasses.replace(result, warnings=(note, *result.warnings), esm=esm)


def _frame_budget(fit):
    """Decorate ``fit_trial``: a trial longer than ``options.frame_budget`` is thinned first
    (:func:`thin_frames`) and the result says so in its warnings."""

    @functools.wraps(fit)
    def wrapper(trial, subject=None, side=None, options=None, progress=None):
        budget = (options or FitOptions()).frame_budget
        if isinstance(trial, (list, tuple)) and len(trial) > 1:  # the trials' own frames kept
            frames = tuple(t.n_frames for t in trial)
            options = dataclasses.replace(options or FitOptions(), trial_frames=frames)
            trial = combine_trials(list(trial))
        one = trial[0] if isinstance(trial, (list, tuple)) and trial else trial
        if not isinstance(one, MarkerTrial) or not budget or one.n_frames <= budget:
            return fit(trial, subject, side, options, progress)  # as it is
        thinned, note = thin_frames(one, budget)
        if options is not None and options.trial_frames:  # every k-th frame of each trial
            kept = np.arange(0, one.n_frames, -(-one.n_frames // budget))
            ends = np.cumsum(options.trial_frames)
            counts = np.bincount(np.searchsorted(ends, kept, side="right"),
                                 minlength=len(ends))  # fmt: skip
            options = dataclasses.replace(options, trial_frames=tuple(int(n) for n in counts if n))
        return _with_note(fit(thinned, subject, side, options, progress), note)

    return wrapper


@screened_fit  # outlier frames dropped and reported (handmodel.trials.outliers)
@plausible_fit  # marker order along each digit checked, implausible lengths flagged
@_frame_budget  # long trials thinned to the frame budget (FitOptions.frame_budget)
def fit_trial(
    trial: MarkerTrial | list[MarkerTrial],
    subject: str | None = None,
    side: str | None = None,
    options: FitOptions | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> FitResult:
    """Estimate a subject's hand from one marker trial.

    Args:
        trial: the markers (any lab frame, metres), or several trials of one subject (a grasp
            and a calibration motion) to fit together.
        subject: subject id (default: the trial's, else "subject").
        side: "right" or "left" (default: the trial's, else inferred from the markers).
        options: estimator settings.
        progress: called with ``(step, total)`` after each digit of each optimization step
            and, with intervals (``options.bootstrap``), after each digit's intervals (for
            progress bars: the last call has ``step == total``).

    Returns:
        A FitResult; with the refined method its ``esm`` holds the paper's ESM fit.

    Raises:
        FitError: a digit has too few complete frames.
    """
    options = options or FitOptions()
    if options.bootstrap:  # fit, then intervals on every length
        return with_intervals(trial, subject, side, options, progress)
    if isinstance(trial, (list, tuple)):
        if not trial:
            raise FitError("no trial to fit")
        trial = combine_trials(list(trial))
    w = WRIST_MARKER
    if options.points == "centres" or (trial.has(w) and trial.kind(w) == "centre"):  # keypoints
        return fit_keypoints(trial, subject, side)
    result = fit_markers(trial, subject, side, options, progress)
    params = with_shaft_markers(result.params, trial)  # the shaft protocol's markers, if any
    if params is not result.params:
        result = dataclasses.replace(result, params=params)
    return with_cluster_lengths(result, trial, options)  # the cluster protocol's, if any


def with_cluster_variances(unc, clusters: ClusterFit, options):
    """The marker fit's uncertainty with the cluster protocol's variances on the links it
    estimates (:func:`handmodel.estimate.clusterfit.cluster_variances`: frames, drift and the
    reference's prior; no other source applies to them)."""
    var = {k: np.array(v, dtype=float) ** 2 for k, v in unc.sd_by_source_m.items()}
    by_digit = cluster_variances(clusters, options.seed, options.bootstrap)
    for d, sources in by_digit.items():
        i, cols = DIGITS.index(d), list(clusters.digits[d].links)
        for k in var:
            v = sources.get(k)
            var[k][i, cols] = 0.0 if v is None else v[np.array(cols) - 1]
    sd = {k: np.sqrt(v) for k, v in var.items()}
    return LinkUncertainty(sd, combine(sd, unc.student_t), unc.student_t)


def with_intervals(trial: MarkerTrial | list[MarkerTrial], subject, side, options, progress=None):
    """Fit (:func:`fit_trial` without intervals), then attach 95 % intervals to every length
    with every source of uncertainty (:mod:`handmodel.estimate.uncertainty`: frame noise by
    ``options.bootstrap`` block-bootstrap replicates drawn with seed ``options.seed``, the
    priors, drift between time blocks within each trial).

    The intervals go to each digit's ``links_ci95_m``, the per-source SDs to
    ``links_sd_by_source_m``; the result's ``seconds`` include them. ``progress`` counts the
    intervals too: one step per digit after the fit's own steps, in the same total.
    """
    trials = list(trial) if isinstance(trial, (list, tuple)) else [trial]
    frames = tuple(options.trial_frames) or tuple(t.n_frames for t in trials)
    trial = combine_trials(trials) if len(trials) > 1 else trials[0]
    if sum(frames) != trial.n_frames:  # frames dropped since: blocks over the whole
        frames = (trial.n_frames,)
    t0 = time.perf_counter()
    # the trial is screened already (fit_trial's outer decorator): fit it as it is, or the
    # screen would run again on the cleaned trial and drop (and report) more frames
    point_fit = fit_trial.__wrapped__  # the frame budget, without the screen
    fit_total = [0]  # the point fit's own total of steps (0: it reports none)

    def fit_step(step: int, total: int) -> None:
        fit_total[0] = total
        progress(step, total + len(DIGITS))

    def interval_step(digits_done: int) -> None:
        progress(fit_total[0] + digits_done, fit_total[0] + len(DIGITS))

    point_options = dataclasses.replace(options, bootstrap=0)
    result = point_fit(trial, subject, side, point_options, fit_step if progress else None)
    if result.method == "keypoints":
        unc = keypoint_uncertainty(trial, list(frames), options.seed, options.bootstrap,
                                   options.keypoint_bias_sd, options.trials_repeat)  # fmt: skip
        if progress:
            interval_step(len(DIGITS))
    else:
        unc = marker_uncertainty(trial, result, options, list(frames),
                                 replicates=options.bootstrap,
                                 progress=interval_step if progress else None)  # fmt: skip
        if options.keypoint_bias_sd > 0:  # a keypoint detector's bias says nothing of markers
            note = (f"keypoint_bias_sd {options.keypoint_bias_sd:g} ignored: these are skin "
                    "markers, not keypoints")  # fmt: skip
            result = dataclasses.replace(result, warnings=(*result.warnings, note))
        if result.clusters is not None:  # the point fit's own cluster estimate
            unc = with_cluster_variances(unc, result.clusters, options)
    if options.trials_repeat and len(frames) < 2:
        note = "repeated trials (trials_repeat) ignored: one trial has no spread between trials"
        result = dataclasses.replace(result, warnings=(*result.warnings, note))
    result = attach(result, unc)
    return dataclasses.replace(result, seconds=time.perf_counter() - t0)
