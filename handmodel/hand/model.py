"""HandModel: a Pinocchio model of a hand URDF with its fingertip frames."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from ..errors import ModelError
from ..names import DIGITS, JOINT_NAMES
from .parameters import HandParameters
from .template import _read_urdf, parameters_from_urdf, render_urdf


class HandModel:
    """Forward kinematics of a 25-DOF hand URDF through Pinocchio.

    Build with :meth:`from_parameters` or :meth:`from_urdf`. Configurations ``q`` are arrays in
    Pinocchio's joint order (:attr:`joint_names`) or mappings from joint name to angle
    (missing joints are zero).

    Attributes:
        urdf: the URDF text.
        params: the HandParameters, when known (rendered by handmodel).
        joint_names: the 25 joint names in the order of q.
    """

    def __init__(self, urdf: str, params: HandParameters | None = None):
        import pinocchio as pin

        self.urdf = urdf
        self.params = params
        try:
            self.model = pin.buildModelFromXML(urdf)
        except Exception as exc:  # pinocchio raises ValueError/RuntimeError with C++ text
            raise ModelError(f"Pinocchio cannot build the URDF: {exc}") from None
        self.data = self.model.createData()
        self.joint_names: tuple[str, ...] = tuple(self.model.names[1:])
        missing = sorted(set(JOINT_NAMES) - set(self.joint_names))
        if missing or self.model.nq != 25:
            raise ModelError(
                f"the URDF is not a 25-DOF handmodel hand (nq = {self.model.nq}, "
                f"missing joints: {', '.join(missing) or 'none'})"
            )
        self._q_index = {
            n: self.model.joints[self.model.getJointId(n)].idx_q for n in self.joint_names
        }
        self._tip_ids = []
        for d in DIGITS:
            name = f"{d}_tip"
            if not self.model.existFrame(name):
                raise ModelError(f"the URDF has no fingertip frame {name}")
            self._tip_ids.append(self.model.getFrameId(name))
        self._palm_id = self.model.getFrameId("palm")
        self.lower = self.model.lowerPositionLimit.copy()
        self.upper = self.model.upperPositionLimit.copy()
        self._pin = pin

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_parameters(cls, params: HandParameters) -> HandModel:
        """Render ``params`` through the template and build the model."""
        return cls(render_urdf(params), params)

    @classmethod
    def from_urdf(cls, urdf: str | Path) -> HandModel:
        """Build from a URDF file or text; parameters are recovered when embedded."""
        text, _ = _read_urdf(urdf)
        try:
            params = parameters_from_urdf(text)
        except ModelError:
            params = None
        return cls(text, params)

    # ------------------------------------------------------------------ configurations
    @property
    def nq(self) -> int:
        return self.model.nq

    def q_index(self, joint: str) -> int:
        """Index of a joint's angle in q."""
        try:
            return self._q_index[joint]
        except KeyError:
            raise ModelError(f"the model has no joint {joint!r}") from None

    def as_q(self, q: np.ndarray | Mapping[str, float]) -> np.ndarray:
        """q as an array (..., 25) in Pinocchio's order, from an array or a name mapping."""
        if isinstance(q, Mapping):
            out = np.zeros(self.nq)
            for name, value in q.items():
                out[self.q_index(name)] = float(value)
            return out
        q = np.asarray(q, dtype=float)
        if q.shape[-1] != self.nq:
            raise ModelError(
                f"q has {q.shape[-1]} values per configuration; the hand has {self.nq}"
            )
        return q

    def random_configuration(self, rng: np.random.Generator, n: int | None = None) -> np.ndarray:
        """Uniform random configurations within the joint limits ((n, 25) or (25,))."""
        shape = (self.nq,) if n is None else (n, self.nq)
        return rng.uniform(self.lower, self.upper, size=shape)

    # ------------------------------------------------------------------ kinematics
    def frame_in_palm(self, q: np.ndarray | Mapping[str, float], frame: str) -> np.ndarray:
        """4x4 placement of a named frame in the palm frame at one configuration."""
        pin = self._pin
        q = self.as_q(q)
        pin.framesForwardKinematics(self.model, self.data, q)
        fid = self.model.getFrameId(frame)
        if fid >= self.model.nframes:
            raise ModelError(f"the model has no frame {frame!r}")
        return (self.data.oMf[self._palm_id].inverse() * self.data.oMf[fid]).homogeneous

    def fingertips(self, q: np.ndarray | Mapping[str, float]) -> np.ndarray:
        """Fingertip marker positions in the palm frame.

        Args:
            q: (25,), (T, 25) or a joint-name mapping.

        Returns:
            (5, 3) or (T, 5, 3), digits in the order thumb, index, middle, ring, little.
        """
        q = self.as_q(q)
        if q.ndim == 1:
            return self._tips_one(q)
        return np.stack([self._tips_one(qi) for qi in q.reshape(-1, self.nq)]).reshape(
            *q.shape[:-1], 5, 3
        )

    def fingertips_in_root(self, q: np.ndarray | Mapping[str, float]) -> np.ndarray:
        """Fingertip positions in the root (forearm) frame, (5, 3) for one configuration."""
        q = self.as_q(q)
        self._pin.framesForwardKinematics(self.model, self.data, q)
        return np.array([self.data.oMf[i].translation for i in self._tip_ids])

    def _tips_one(self, q: np.ndarray) -> np.ndarray:
        pin = self._pin
        pin.framesForwardKinematics(self.model, self.data, q)
        palm_inv = self.data.oMf[self._palm_id].inverse()
        return np.array([(palm_inv * self.data.oMf[i]).translation for i in self._tip_ids])

    def joint_origins_in_palm(self, q: np.ndarray | Mapping[str, float] | None = None) -> dict:
        """Origin of every joint in the palm frame, by joint name (q = 0 by default)."""
        pin = self._pin
        q = np.zeros(self.nq) if q is None else self.as_q(q)
        pin.forwardKinematics(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        palm_inv = self.data.oMf[self._palm_id].inverse()
        out = {}
        for jid, name in enumerate(self.model.names):
            if jid == 0:
                continue
            out[name] = (palm_inv * self.data.oMi[jid]).translation.copy()
        for d, fid in zip(DIGITS, self._tip_ids):
            out[f"{d}_tip"] = (palm_inv * self.data.oMf[fid]).translation.copy()
        return out
