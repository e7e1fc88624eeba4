"""The underactuated ARMAR-6 hand: two motors, five tendons, fourteen joints.

One motor pulls the tendons of the four fingers, one the thumb's. Each
finger has its own tendon; the finger motor drives them through an ideal
differential (a whiffletree), so every finger tendon sees the same commanded
excursion and one blocked finger does not stop the others.

Tendon law per finger f with joints j:

    s      = sum_j r_j q_j                      tendon excursion (m)
    T      = clip(k_t (m - s) - d_t s_dot, 0, T_max)   tension (N), a tendon only pulls
    tau_j  = r_j T - k_j q_j                    joint torque (N m)

`m` is the motor's excursion, which moves towards the commanded closure
`c * m_closed` (c in [0, 1]) at a limited speed, so that a closing takes
`closing_time` seconds as on the real hand. The return springs have
k_j = kappa * r_j: in free space every joint of a finger then bends by the
same angle T / kappa, so the fingers curl evenly, and when a phalanx is blocked
the tension rises and the joints beyond it keep closing (the adaptive wrap).

Chosen figures (the real hand's are not published):
  moment arms r = (10, 8, 6) mm for proximal, middle, distal; thumb (10, 6) mm;
  kappa = 25 N/rad (a joint needs T = 39 N to reach its 1.57 rad limit);
  T_max = 80 N (proximal torque up to 0.8 N m, about 8-12 N at a fingertip);
  k_t = 5000 N/m, d_t = 20 N s/m; m_closed = excursion at the closed limits
  plus T_max / k_t, so a free finger is pressed into its limits at T_max.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from vhgrasp.robot.armar6 import FINGER_CLOSED, FINGERS
# The settings are part of the station's configuration, which vhgrasp/ holds.
from vhgrasp.robot.station_config import HandDriverConfig

__all__ = ["HandDriver", "HandDriverConfig"]


class HandDriver(LeafSystem):
    """Two motor closures in, fourteen finger joint torques out.

    Input ports:
        finger_motor (1): commanded closure of the four fingers, 0 open .. 1 closed.
        thumb_motor (1): commanded closure of the thumb.
        hand_state (2 n): joint positions then velocities of the hand; `position_indices`
            and `velocity_indices` say where each joint (in armar6.HAND_JOINT_NAMES order) is.
    Output ports:
        joint_torques (14): in armar6.HAND_JOINT_NAMES order.
        tendon_tension (5): per finger, in FINGERS order (N).
        motor_excursion (2): finger and thumb motor excursion (m).
    """

    def __init__(self, config: HandDriverConfig = HandDriverConfig(), num_state: int | None = None,
                 position_indices=None, velocity_indices=None):
        super().__init__()
        self.config = config
        p = config
        self._arms = [np.asarray(p.finger_moment_arms if len(f.segments) == 3 else p.thumb_moment_arms)
                      for f in FINGERS]
        self._motor_of_finger = [0 if f.motor == "fingers" else 1 for f in FINGERS]
        num_joints = sum(len(a) for a in self._arms)
        num_state = num_state or 2 * num_joints
        self._q_index = np.asarray(position_indices if position_indices is not None else range(num_joints))
        self._v_index = np.asarray(velocity_indices if velocity_indices is not None
                                   else range(num_joints, 2 * num_joints))
        self._slices = np.cumsum([0] + [len(a) for a in self._arms])
        # The excursion at which each motor is "closed": the larger of its
        # tendons' excursion at the joint limits, plus the stretch that gives T_max.
        closed = [float(a.sum() * FINGER_CLOSED) for a in self._arms]
        self.motor_closed = np.array([
            max(c for c, m in zip(closed, self._motor_of_finger) if m == motor) for motor in (0, 1)
        ]) + p.max_tension / p.tendon_stiffness
        self._motor_speed = self.motor_closed / p.closing_time

        self.DeclareVectorInputPort("finger_motor", 1)
        self.DeclareVectorInputPort("thumb_motor", 1)
        self._state_port = self.DeclareVectorInputPort("hand_state", num_state)
        self._motor_state = self.DeclareDiscreteState(2)
        self.DeclarePeriodicDiscreteUpdateEvent(p.update_period, 0.0, self._update_motors)
        self.DeclareVectorOutputPort("joint_torques", num_joints, self._calc_torques)
        self.DeclareVectorOutputPort("tendon_tension", len(FINGERS), self._calc_tension_output)
        self.DeclareVectorOutputPort("motor_excursion", 2, self._calc_motor_output)

    def _commanded(self, context) -> np.ndarray:
        c = np.array([self.get_input_port(0).Eval(context)[0], self.get_input_port(1).Eval(context)[0]])
        if not np.all(np.isfinite(c)):
            raise ValueError(f"hand motor command must be finite, got {c}")
        return np.clip(c, 0.0, 1.0) * self.motor_closed

    def _update_motors(self, context, discrete_state):
        # The command is read here only: torques follow the motors, not the command.
        m = context.get_discrete_state(self._motor_state).get_value()
        step = self._motor_speed * self.config.update_period
        target = self._commanded(context)
        discrete_state.get_mutable_vector(self._motor_state).SetFromVector(m + np.clip(target - m, -step, step))

    def _tensions(self, context) -> tuple[np.ndarray, np.ndarray]:
        p = self.config
        x = self._state_port.Eval(context)
        q, v = x[self._q_index], x[self._v_index]
        m = context.get_discrete_state(self._motor_state).get_value()
        tensions = np.empty(len(self._arms))
        for f, arms in enumerate(self._arms):
            sl = slice(self._slices[f], self._slices[f + 1])
            s, s_dot = arms @ q[sl], arms @ v[sl]
            tension = p.tendon_stiffness * (m[self._motor_of_finger[f]] - s) - p.tendon_damping * s_dot
            tensions[f] = min(max(tension, 0.0), p.max_tension)
        return tensions, q

    def _calc_torques(self, context, output: BasicVector):
        tensions, q = self._tensions(context)
        tau = np.empty(len(q))
        for f, arms in enumerate(self._arms):
            sl = slice(self._slices[f], self._slices[f + 1])
            tau[sl] = arms * tensions[f] - self.config.spring_per_moment_arm * arms * q[sl]
        output.SetFromVector(tau)

    def _calc_tension_output(self, context, output: BasicVector):
        output.SetFromVector(self._tensions(context)[0])

    def _calc_motor_output(self, context, output: BasicVector):
        output.SetFromVector(context.get_discrete_state(self._motor_state).get_value())
