"""The ``handmodel`` command line: its grammar (:func:`build_parser`: synth, fit, plan,
evaluate, ik, view, export, demo, batch) and :func:`main`, which runs one command of
:mod:`handmodel.apps.commands`.

Every subcommand turns the package's errors into one line on stderr and a non-zero exit
status (2 for bad input, 130 when interrupted).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
import warnings
from pathlib import Path

from ..errors import HandModelError
from ..version import __version__
from . import commands
from .commands import one_line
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
    p.set_defaults(func=commands.cmd_synth)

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
    p.set_defaults(func=commands.cmd_fit)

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
    p.set_defaults(func=commands.cmd_plan)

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
    p.set_defaults(func=commands.cmd_evaluate)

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
    p.set_defaults(func=commands.cmd_ik)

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
                   help=f"TCP port (default {commands.DEFAULT_VIEW_PORT}; 0: any free port). "
                   "A busy port is an error")  # fmt: skip
    p.add_argument("--force", action="store_true", help="overwrite the HTML file")
    _add_trial_options(p)
    p.set_defaults(func=commands.cmd_view)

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
    p.set_defaults(func=commands.cmd_export)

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
    p.set_defaults(func=commands.cmd_demo)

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
    p.set_defaults(func=commands.cmd_batch)
    return parser


class _Signal(KeyboardInterrupt):
    """SIGTERM or SIGHUP, raised like Ctrl-C so that every cleanup runs."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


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
        text = f"handmodel {command}: warning: {one_line(message)}"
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
        print(f"handmodel {name}: error: {one_line(exc)}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # the reader went away (`handmodel ... | head`): stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    except OSError as exc:  # a folder we cannot write, a full disk
        if state.get("signal"):
            return interrupted()
        what = exc.strerror or type(exc).__name__
        where = f": {exc.filename}" if exc.filename else ""
        print(f"handmodel {name}: error: {one_line(what + where)}", file=sys.stderr)
        return 2
    except Exception as exc:  # a bug or a library's surprise: still one line, no traceback
        if state.get("signal"):
            return interrupted()
        if os.environ.get("HANDMODEL_DEBUG"):
            raise
        print(f"handmodel {name}: error: unexpected {type(exc).__name__}: {one_line(exc)} "
              "(set HANDMODEL_DEBUG=1 for a traceback)", file=sys.stderr)  # fmt: skip
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
