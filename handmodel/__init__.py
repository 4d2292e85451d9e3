"""handmodel: subject-specific 25-DOF kinematic hand models from optical motion capture.

From a trial of dorsal skin markers, estimate a subject's link lengths (the cost of Yang et
al.'s ESM, minimized with CMA-ES, plus a refined skin model), render a per-subject URDF from
a parameterized xacro hand, predict fingertips with Pinocchio, and compare with the SANTOS
(Buchholz) baseline. SI units and REP-103 frames throughout (see docs/method.md).

Example:
    >>> import handmodel as hm
    >>> trial = hm.load_trial("S01.trc")                     # doctest: +SKIP
    >>> fit = hm.fit_trial(trial)                            # doctest: +SKIP
    >>> model = hm.HandModel.from_parameters(fit.params)     # doctest: +SKIP
"""

from .errors import (
    DependencyError,
    FitError,
    HandModelError,
    MissingMarkerError,
    ModelError,
    OutputExistsError,
    ParameterError,
    TrialError,
    UnitsError,
)
from .estimate.fit import fit_trial
from .estimate.result import FitOptions, FitResult
from .evaluation.accuracy import Evaluation, evaluate
from .export.mjcf import export_mjcf, urdf_to_mjcf
from .export.urdf import export_urdf
from .hand.digit import DigitParameters
from .hand.model import HandModel
from .hand.parameters import HandParameters
from .hand.template import parameters_from_urdf, render_urdf
from .motion.ik import estimate_posture
from .motion.posture import Posture
from .simulate.synth import (
    GraspSpec,
    SimulatedTrial,
    SkinArtefacts,
    simulate_cohort,
    simulate_grasp,
)
from .trials.formats import load_trial, write_trial
from .trials.markers import MarkerTrial
from .trials.markerset import MarkerSet
from .version import __version__

# Documented module paths kept as attributes (README: ``handmodel.ik.solve``,
# ``hm.synth.simulate_study``, ``handmodel.viewer.build_scene``, ``handmodel.study.viewer_data``);
# imported on first use, so that ``import handmodel`` does not start the viewer's stack.
_ALIASES = {
    "ik": "handmodel.motion.ik",
    "synth": "handmodel.simulate.synth",
    "study": "handmodel.apps.study",
    "viewer": "handmodel.apps.viewer",
}


def __getattr__(name: str):
    if name in _ALIASES:
        import importlib

        module = importlib.import_module(_ALIASES[name])
        globals()[name] = module
        return module
    raise AttributeError(f"module 'handmodel' has no attribute {name!r}")


__all__ = [
    "DependencyError",
    "DigitParameters",
    "Evaluation",
    "FitError",
    "FitOptions",
    "FitResult",
    "GraspSpec",
    "HandModel",
    "HandModelError",
    "HandParameters",
    "MarkerSet",
    "MarkerTrial",
    "MissingMarkerError",
    "ModelError",
    "OutputExistsError",
    "ParameterError",
    "Posture",
    "SimulatedTrial",
    "SkinArtefacts",
    "TrialError",
    "UnitsError",
    "__version__",
    "estimate_posture",
    "evaluate",
    "export_mjcf",
    "export_urdf",
    "fit_trial",
    "ik",
    "load_trial",
    "parameters_from_urdf",
    "render_urdf",
    "simulate_cohort",
    "simulate_grasp",
    "study",
    "synth",
    "urdf_to_mjcf",
    "viewer",
    "write_trial",
]
