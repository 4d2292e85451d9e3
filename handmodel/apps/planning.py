"""Plan a session: the interval half-width every link will have with a given protocol.

Before recording, a lab picks its protocol (marker set, motion, measured placements or not)
knowing what each link's 95 % interval will be: :func:`plan` simulates subjects of the
anthropometric population on both simulators (ours and, with the ``myohand`` extra, MyoHand)
with that protocol, fits each with the default options and intervals
(:mod:`handmodel.estimate.uncertainty`), and reports per link the expected half-width (the
subjects' median: :func:`mixture_median`, :func:`pooled_over_fingers`), the subjects' range
and what it rests on. ``benchmarks/bench_coverage.py`` measures the same half-widths (and
whether the intervals hold the truth) on its own cohort; docs/results/plan.md compares the
two, and with a third, larger cohort (``experiments/plan_population.py``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np

from ..errors import DependencyError, HandModelError
from ..estimate.fit import fit_trial
from ..estimate.result import FitOptions, major_sources, share_words, source_legend
from ..estimate.uncertainty import REPLICATES
from ..hand.placements import load_placements, simulated_placements
from ..names import DIGITS, FINGERS
from ..output import check_writable, write_atomic
from ..simulate import studies, synth

MARKERSETS = ("paper", "keypoints", "shaft", "cluster")
"""``paper``: the paper's 21 skin markers; ``keypoints``: joint-centre keypoints (markerless);
``shaft``: the paper's markers plus one on the dorsal shaft of every metacarpal and phalanx;
``cluster``: the paper's markers, one on each finger metacarpal's shaft and a rigid triad on
every phalanx and the thumb's metacarpal."""
MOTIONS = ("grasp", "grasp+calibration", "grasp+spread")
"""A grasp; with the levels calibration; with the calibration and its spread segment (the
fingers spread, the thumb circles its CMC: ``synth --calibration spread``)."""
PLAN_SUBJECTS = 10
"""Simulated subjects per simulator by default: a per-link median of few subjects moves by
tens of per cent by sampling alone (MyoHand's thumb, docs/results/plan.md), and that spread
falls as one over the root of their number; ten cost about 20 fits of a second each."""
SIMULATORS = ("ours", "myohand")
MARKER_NOISE_M = synth.SkinArtefacts().noise_m
"""The simulated markers' noise by default: the simulators' 0.3 mm per coordinate."""
KEYPOINT_NOISE_M = 0.003
"""The simulated keypoints' noise by default: 3 mm per coordinate."""
LINK_NAMES = {
    "thumb": ("wrist-CMC", "metacarpal", "proximal", "distal"),
    **{f: ("wrist-MCP", "proximal", "middle", "distal") for f in FINGERS},
}


@dataclass(frozen=True)
class Plan:
    """Expected 95 % half-widths per simulator, digit and link (metres), and the median
    variance share of every source per link.

    Attributes:
        markerset, motion: the protocol.
        placement_sds_m: the placements file's SDs (marker -> m), empty without one.
        subjects: simulated subjects per simulator.
        noise_m: SD of the simulated markers' (keypoints') white noise per coordinate.
        half_width_m: simulator -> (5, 4) median half-widths.
        shares: simulator -> (5, 4) dict of source -> median share of the variance.
        skipped: simulators that could not run (and why).
        without_skin_model: simulator -> share of the digit fits (all digits, subjects)
            whose skin model the data did not identify (their links rest on the skin priors
            and are about twice as wide; :func:`mixture_median`).
        per_subject_m: simulator -> (S, 5, 4) every simulated subject's own half-widths:
            how much a new subject's interval may differ from the median.
        without_per_subject: simulator -> (S, 5) which digit fits went without their skin
            model.
        own_weight: simulator -> (5, 4) the weight of each link's own median in its
            half-width, the rest pooled from the other fingers (:func:`pooled_over_fingers`).
    """

    markerset: str
    motion: str
    placement_sds_m: dict[str, float]
    subjects: int
    noise_m: float
    half_width_m: dict[str, np.ndarray]
    shares: dict[str, dict[str, np.ndarray]]
    skipped: dict[str, str] = field(default_factory=dict)
    without_skin_model: dict[str, float] = field(default_factory=dict)
    per_subject_m: dict[str, np.ndarray] = field(default_factory=dict)
    without_per_subject: dict[str, np.ndarray] = field(default_factory=dict)
    own_weight: dict[str, np.ndarray] = field(default_factory=dict)

    def table(self) -> str:
        """A text table: per link the median half-width on each simulator (mm), the range
        of the simulated subjects' own, and the largest sources of its variance."""
        sims = list(self.half_width_m)
        head = " ".join(f"{'+-mm ' + s:>12} {'subjects':>11}" for s in sims)
        with_file = ""
        if self.placement_sds_m:
            with_file = f", placements file ({len(self.placement_sds_m)} markers)"
        lines = [
            f"protocol: {self.markerset}, {self.motion}{with_file}; {self.noise_m * 1e3:.2f} mm "
            f"of {'keypoint' if self.markerset == 'keypoints' else 'marker'} noise; "
            f"{self.subjects} simulated subject{'s' if self.subjects != 1 else ''} per "
            "simulator",
            f"{'digit':<7} {'link':<11} {head}  rests on ({sims[0]})",
        ]
        named: set[str] = set()  # the sources the table names, for its legend
        for i, d in enumerate(DIGITS):
            for j, name in enumerate(LINK_NAMES[d]):
                cells = " ".join(f"{self.half_width_m[s][i, j] * 1e3:12.2f} "
                                 f"{self._range_mm(s, i, j):>11}" for s in sims)  # fmt: skip
                sh = self.shares[sims[0]]
                top = major_sources({k: float(sh[k][i, j]) for k in sh})
                named.update(k for _, k in top)
                words = share_words(top)
                lines.append(f"{d:<7} {name:<11} {cells}  {words}")
        if named:
            lines.append(f"({source_legend(named)})")
        lines.append(
            "(subjects: the smallest and largest of the simulated subjects' own "
            "half-widths; a new subject's may lie outside, the median is the plan)"
        )
        for s, share in self.without_skin_model.items():
            if share > 0:
                lines.append(f"({s}: {100 * share:.0f} % of the digit fits without their skin "
                             "model, whose links are wider; the medians weigh that)")  # fmt: skip
        for s, why in self.skipped.items():
            lines.append(f"({s} skipped: {why})")
        return "\n".join(lines)

    def _range_mm(self, sim: str, i: int, j: int) -> str:
        hw = self.per_subject_m.get(sim)
        if hw is None or hw.size == 0:
            return "-"
        return f"{hw[:, i, j].min() * 1e3:.1f}-{hw[:, i, j].max() * 1e3:.1f}"

    def to_json(self) -> str:
        """JSON text: the protocol and, per simulator, digit and link, the half-width (m)."""
        out = {
            "markerset": self.markerset,
            "motion": self.motion,
            "placement_sds_m": self.placement_sds_m,
            "subjects": self.subjects,
            "noise_m": self.noise_m,
            "half_width_m": {
                s: {d: dict(zip(LINK_NAMES[d], hw[i].tolist())) for i, d in enumerate(DIGITS)}
                for s, hw in self.half_width_m.items()
            },
            "variance_share": {
                s: {
                    d: {
                        name: {k: float(v[i, j]) for k, v in sh.items()}
                        for j, name in enumerate(LINK_NAMES[d])
                    }
                    for i, d in enumerate(DIGITS)
                }
                for s, sh in self.shares.items()
            },
            "without_skin_model": self.without_skin_model,
            "half_width_per_subject_m": {s: v.tolist() for s, v in self.per_subject_m.items()},
            "without_skin_model_per_subject": {
                s: v.tolist() for s, v in self.without_per_subject.items()
            },
            "own_median_weight": {s: v.tolist() for s, v in self.own_weight.items()},
            "skipped": self.skipped,
        }
        return json.dumps(out, indent=2) + "\n"


def _quantile_curve(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sorted values and their plotting positions (k + 1/2) / n: the empirical CDF whose
    0.5 crossing is the sample median, for odd and even n alike."""
    x = np.sort(x)
    return x, (np.arange(x.size) + 0.5) / x.size


def mixture_median(half_width: np.ndarray, without: np.ndarray) -> np.ndarray:
    """Per link the population median (5, 4) of half-widths ``half_width`` (S, 5, 4) of S
    subjects whose digits were fitted with or without their skin model (``without``, S x 5).

    A digit's skin model is identified or not by its own motion (``FitOptions``'s bend-range
    and gain tests), a switch every finger of every subject takes with about the same
    probability, and the links of a digit without it are about twice as wide. Per link the
    median of a few subjects then lands in one state or the other by chance (a cohort of five
    with three such fits of one digit reports the wide state). The median here is that of
    the two states' mixture: each state's half-widths from the link's own fits in it (from
    the same link of the other digits, scaled by their ratio between states, when the link
    has none), weighed by the share of the digit fits in that state. The fingers share
    their fit and are pooled; the thumb (its own fit, and the one a shaft protocol leaves
    without shaft markers) is taken on its own.
    """
    out = np.median(half_width, axis=0)
    for group in (DIGITS[:1], DIGITS[1:]):
        cols = [DIGITS.index(d) for d in group]
        out[cols] = _mixture_median(half_width[:, cols], without[:, cols])
    return out


def _mixture_median(half_width: np.ndarray, without: np.ndarray) -> np.ndarray:
    """:func:`mixture_median` of one group of digits (S, G, 4), pooled."""
    p = float(np.mean(without))
    _, D, L = half_width.shape
    out = np.median(half_width, axis=0)
    if p in (0.0, 1.0):
        return out
    ratio = np.full(L, np.nan)  # per segment: the wide state's median over the narrow one's
    for j in range(L):
        w = half_width[:, :, j]
        r = [np.median(w[without[:, i], i]) / np.median(w[~without[:, i], i])
             for i in range(D) if without[:, i].any() and (~without[:, i]).any()]  # fmt: skip
        ratio[j] = np.median(r) if r else np.nan
    for i in range(D):
        for j in range(L):
            narrow, wide = half_width[~without[:, i], i, j], half_width[without[:, i], i, j]
            if not np.isfinite(ratio[j]):
                continue
            if wide.size == 0:
                wide = narrow * ratio[j]
            if narrow.size == 0:
                narrow = wide / ratio[j]
            (xn, fn), (xw, fw) = _quantile_curve(narrow), _quantile_curve(wide)
            grid = np.linspace(min(xn[0], xw[0]), max(xn[-1], xw[-1]), 4001)
            cdf = (1 - p) * np.interp(grid, xn, fn, 0.0, 1.0) + p * np.interp(
                grid, xw, fw, 0.0, 1.0
            )
            out[i, j] = float(np.interp(0.5, cdf, grid))
    return out


POOL_REPLICATES = 100
"""Bootstrap replicates of the sampling variance of each finger link's median
(:func:`pooled_over_fingers`)."""


def pooled_over_fingers(
    half_width: np.ndarray, without: np.ndarray, seed: int = 0, replicates: int = POOL_REPLICATES
) -> tuple[np.ndarray, np.ndarray]:
    """Per finger phalanx the :func:`mixture_median`, pooled with the same segment of the
    other three fingers as far as their differences are not resolved by these subjects.

    One phalanx's median of a few subjects moves by tens of per cent by sampling alone with the
    shaft markers (a subject's half-width differs from another's by as much; the benchmark
    median's spread in docs/results/plan_shaft.md), while the same segment of the four fingers
    rests on the same sources. Per segment (proximal, middle, distal) this is the empirical-
    Bayes estimate in log half-width: each finger's median moves toward the four fingers' mean
    by the share of its own sampling variance (bootstrap over the subjects) in its total, the
    between-finger variance estimated from the four medians' spread beyond that sampling
    variance. Differences the subjects do resolve stay; the thumb (its own fit) and the wrist-
    MCP links are left as they are.

    Args:
        half_width: (S, 5, 4) every subject's half-widths.
        without: (S, 5) which digit fits went without their skin model.
        seed: seed of the bootstrap over subjects.
        replicates: its replicates.

    Returns:
        The (5, 4) plan, and (5, 4) the weight of every link's own median in it (1 where
        nothing was pooled).
    """
    own = mixture_median(half_width, without)
    weight = np.ones_like(own)
    n = half_width.shape[0]
    if n < 3 or not np.all(own > 0):  # no spread between subjects to speak of
        return own, weight
    draws = np.random.default_rng(seed).integers(0, n, (replicates, n))
    logs = np.log([mixture_median(half_width[a], without[a]) for a in draws])
    sampling = np.var(logs, axis=0)  # (5, 4)
    out = own.copy()
    fingers = slice(1, None)
    for j in range(1, own.shape[1]):
        y, s2 = np.log(own[fingers, j]), sampling[fingers, j]
        between = max(0.0, float(np.var(y, ddof=1) - np.mean(s2)))
        w = between / (between + s2) if between > 0 else np.zeros_like(s2)
        out[fingers, j] = np.exp(np.mean(y) + w * (y - np.mean(y)))
        weight[fingers, j] = w
    return out, weight


def subject_spread(
    per_subject: np.ndarray, seed: int = 0, replicates: int = 2000, level: float = 0.95
) -> tuple[np.ndarray, np.ndarray]:
    """How far a per-link median of these subjects moves by sampling alone.

    Args:
        per_subject: (S, ...) every subject's half-widths.
        seed: seed of the bootstrap over subjects.
        replicates: bootstrap replicates.
        level: the spread's coverage.

    Returns:
        The lower and upper ends (each of shape ``per_subject.shape[1:]``) of the ``level``
        range of the median of S subjects drawn with replacement, relative to the sample's
        median (-0.2 and 0.3: from 20 % below to 30 % above it).
    """
    x = np.asarray(per_subject, dtype=float)
    draws = np.random.default_rng(seed).integers(0, x.shape[0], (replicates, x.shape[0]))
    medians = np.median(x[draws], axis=1) / np.median(x, axis=0) - 1.0
    tail = (1.0 - level) / 2
    return np.quantile(medians, tail, axis=0), np.quantile(medians, 1.0 - tail, axis=0)


def plan(
    markerset: str = "paper",
    motion: str = "grasp+calibration",
    placements=(),
    subjects: int = PLAN_SUBJECTS,
    simulators: tuple[str, ...] = SIMULATORS,
    seed: int = 1,
    noise_m: float | None = None,
) -> Plan:
    """Expected half-widths of every link for a protocol (see the module doc).

    Args:
        markerset: one of :data:`MARKERSETS`.
        motion: one of :data:`MOTIONS` (keypoints: the grasp only).
        placements: rows of a placements file (:func:`handmodel.hand.placements.load_placements`):
            their SDs are the planned measurement SDs (the offsets are the subject's own).
        subjects: simulated subjects per simulator.
        simulators: which simulators (MyoHand needs the ``myohand`` extra; skipped, with the
            reason, when it is missing).
        seed: seed of the simulated cohort (default 1: not the benchmark's cohort, seed 0,
            so that docs/results/plan.md compares out of sample).
        noise_m: SD (m) of the white noise per coordinate of the simulated markers (the
            lab's camera system; default :data:`MARKER_NOISE_M`) or keypoints (markerset
            ``keypoints``; default :data:`KEYPOINT_NOISE_M`). The skin artefacts stay the
            simulators' defaults.
    """
    if markerset not in MARKERSETS or motion not in MOTIONS or subjects < 1:
        raise HandModelError(
            f"plan: markerset must be one of {', '.join(MARKERSETS)}, motion one of "
            f"{', '.join(MOTIONS)} and subjects >= 1 (got {markerset}, {motion}, {subjects})"
        )
    if noise_m is None:
        noise_m = KEYPOINT_NOISE_M if markerset == "keypoints" else MARKER_NOISE_M
    if not (np.isfinite(noise_m) and noise_m >= 0.0):
        raise HandModelError(f"plan: the noise SD must be finite and >= 0, got {noise_m} m")
    skin = None if markerset == "keypoints" else synth.SkinArtefacts(noise_m=float(noise_m))
    sds = {label: sd for label, _, sd in placements}
    spec = synth.GraspSpec(duration_s=10.0, rate_hz=60.0, cycles=3)
    half, shares, skipped, without, per_subject, flags = {}, {}, {}, {}, {}, {}
    pool_weight = {}
    for sim_name in simulators:
        try:
            marker_set = markerset if markerset in studies.MARKERSETS else "paper"
            study = studies.simulate_study(subjects, seed, "right", spec, skin, True, sim_name,
                                           marker_set, motion == "grasp+spread")  # fmt: skip
        except (ImportError, DependencyError) as exc:
            skipped[sim_name] = str(exc).splitlines()[0]
            continue
        hw, sh, no_skin = [], [], []
        for k, (grasp, cal) in enumerate(study):
            if markerset == "keypoints":
                trials = [synth.keypoint_trial(grasp, noise_m, seed + k)]
            else:
                trials = [grasp.trial] + ([cal.trial] if motion != "grasp" else [])
            rows = ()
            if sds and markerset != "keypoints":  # what this lab would measure
                rows = simulated_placements(
                    grasp, sds, seed * 1000 + k, FitOptions().nail_height_ratio
                )
            opts = FitOptions(seed=seed + k, bootstrap=REPLICATES, placements=rows)
            fit = fit_trial(trials, options=opts)
            p = fit.params
            no_skin.append([fit.method != "keypoints" and not fit.digits[d].skin_model
                            for d in DIGITS])  # fmt: skip
            ci = np.array([p.digit(d).links_ci95_m for d in DIGITS])  # (5, 4, 2)
            hw.append((ci[..., 1] - ci[..., 0]) / 2)
            by = [p.digit(d).links_sd_by_source_m for d in DIGITS]
            var = {s: np.array([b[s] for b in by]) ** 2 for s in by[0]}
            total = sum(var.values())
            sh.append({s: v / np.where(total > 0, total, 1.0) for s, v in var.items()})
        per_subject[sim_name], flags[sim_name] = np.array(hw), np.array(no_skin, dtype=bool)
        half[sim_name], pool_weight[sim_name] = pooled_over_fingers(
            per_subject[sim_name], flags[sim_name], seed
        )
        without[sim_name] = float(np.mean(no_skin))
        shares[sim_name] = {s: np.median(np.array([x[s] for x in sh]), axis=0) for s in sh[0]}
    if not half:
        raise HandModelError(f"plan: no simulator could run ({'; '.join(skipped.values())})")
    return Plan(markerset, motion, sds, subjects, float(noise_m), half, shares, skipped, without,
                per_subject, flags, pool_weight)  # fmt: skip


def run_plan(markerset, motion, placements_path, simulator, subjects, seed, json_path, force,
             noise_m=None):  # fmt: skip
    """``handmodel plan``: print the plan's table, write its JSON to ``json_path`` (if given;
    checked before anything runs, never overwritten without ``force``); returns 0."""
    if json_path is not None:
        check_writable(json_path, force)
    placements = load_placements(placements_path) if placements_path is not None else ()
    sims = SIMULATORS if simulator == "both" else (simulator,)
    subjects = PLAN_SUBJECTS if subjects is None else subjects
    result = plan(markerset, motion, placements, subjects, sims, seed, noise_m)
    if json_path is not None:  # before the table: a closed pipe (| head) must not lose it
        write_atomic(json_path, result.to_json(), force=force)
    print(result.table())
    if json_path is not None:
        print(json_path)
    return 0
