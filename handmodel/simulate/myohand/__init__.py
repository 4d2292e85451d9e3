"""MyoHand trials: a second, independent simulator of marker trials on an anatomical hand.

MyoHand is the MuJoCo model of the right wrist and hand of ``myo-sim`` (MyoSuite's model
library, Apache-2.0), derived from the MoBL and 2nd-Hand OpenSim models: bone meshes and
anatomical joint axes that are neither orthogonal nor aligned with any palm frame (23 joints:
pronation, wrist deviation and flexion, thumb CMC flexion and abduction, MP and IP, and per
finger MCP flexion and abduction, PIP and DIP). Its geometry and skin model share nothing with
:mod:`handmodel.simulate.synth` or with the fitter (nothing here comes from
:mod:`handmodel.hand.landmarks` or :mod:`handmodel.estimate`):

- a subject is MyoHand scaled overall to a hand length of the paper's population, then per
  bone by a few percent, with its own hand breadth and thumb base (offset and orientation);
- a marker over a joint sits over the dorsal bone surface at the joint (the most dorsal mesh
  vertex of the two bones within 1.5 mm of the joint anchor along the distal bone), lifted
  along that bone's dorsal direction until it is a soft-tissue thickness away from every bone
  vertex, and moves with the two bones
  by a blend weight (skinning: it turns by ``w`` times the joint's rotation about MyoHand's own
  axes of that joint; ``w`` is one half without artefacts). The fingertip marker sits on the
  nail, rigidly on the distal phalanx; the WRIST marker on the back of the hand over the
  capitate's head, 15-25 mm from the wrist joint centre;
- skin artefacts: the blend weight varies per marker, the skin slides along the distal bone in
  proportion to the joint's rotation, the tissue is compressed in proportion to it, plus the
  measurement noise, the hand's drift in the lab and the occlusion gaps of our simulator.

The truth is written in our model's form (:class:`~handmodel.hand.parameters.HandParameters` in the
palm frame of docs/method.md: origin at MyoHand's wrist flexion/deviation anchor, x toward the third
MCP's flexion anchor, y along MCP V -> MCP II, z dorsal), with the true marker placement and
MyoHand's joint angles in the truth arrays. :func:`oracle_parameters` builds the oracle from
them: MyoHand's true hand in our model's form, its skinned markers included (``"blend"``
markers of :mod:`handmodel.hand.markermodel`), and :func:`true_joint_angles` MyoHand's motion in
the oracle's joints.

The modules, in the order they import each other: :mod:`~handmodel.simulate.myohand.model`,
:mod:`~handmodel.simulate.myohand.subject`, :mod:`~handmodel.simulate.myohand.placement`,
:mod:`~handmodel.simulate.myohand.truth`, :mod:`~handmodel.simulate.myohand.trials` and
:mod:`~handmodel.simulate.myohand.oracle`.
"""

from .model import body_vertices, nominal_model
from .oracle import oracle_parameters, true_joint_angles
from .placement import MarkerPlacement, place_markers, rest_qpos
from .subject import MyoHandSubject, myohand_hand_length_m, sample_subject, subject_model
from .trials import (
    MyoHandTrial,
    simulate_calibration,
    simulate_grasp,
    simulate_motion,
    simulate_study,
)
from .truth import true_parameters

__all__ = [
    "MarkerPlacement",
    "MyoHandSubject",
    "MyoHandTrial",
    "body_vertices",
    "myohand_hand_length_m",
    "nominal_model",
    "oracle_parameters",
    "place_markers",
    "rest_qpos",
    "sample_subject",
    "simulate_calibration",
    "simulate_grasp",
    "simulate_motion",
    "simulate_study",
    "subject_model",
    "true_joint_angles",
    "true_parameters",
]
