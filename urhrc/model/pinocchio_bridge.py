"""Build a pinocchio model from a urhrc robot description (the independent reference).

Used by the tests and benchmarks to check urhrc's JAX dynamics, and by
:func:`urhrc.from_urdf`. Touches no files.
"""
from __future__ import annotations

import numpy as np

from .kinematics import dh_transform_np
from .robot import Robot


def to_pinocchio(robot: Robot, with_payload: bool = True):
    """A ``pinocchio.Model`` with the same kinematics and inertials.

    Joint i of the pinocchio model is a revolute-Z joint placed at DH frame i-1,
    so its body frame is DH frame i-1 rotated by q_i; the DH constant part
    ``Tz(d) Tx(a) Rx(alpha)`` (and theta_offset) goes into the next joint's
    placement and into the body inertia. Frames ``dh_1``..``dh_n``,
    ``flange`` and ``sensor`` are added as operational frames.

    Returns:
      ``pinocchio.Model`` (with ``model.gravity`` set from ``robot.gravity``).
    """
    import pinocchio as pin

    dh = np.asarray(robot.dh, float)
    n = robot.n
    model = pin.Model()
    model.gravity = pin.Motion(np.asarray(robot.gravity, float), np.zeros(3))
    parent = 0
    placement = pin.SE3(np.asarray(robot.base, float))
    mass = np.asarray(robot.mass, float)
    com = np.asarray(robot.com, float)
    inertia = np.asarray(robot.inertia, float)
    joint_ids = []
    for i in range(n):
        a, alpha, d, off = dh[i]
        jid = model.addJoint(parent, pin.JointModelRZ(), placement, f"joint_{i + 1}")
        model.armature[model.joints[jid].idx_v] = float(np.asarray(robot.armature)[i])
        # Body frame = DH frame i-1 rotated by q_i about z; DH frame i = body * X_i.
        X = pin.SE3(dh_transform_np(a, alpha, d, off))
        I_i = pin.Inertia(mass[i], com[i], inertia[i])
        if i == n - 1 and with_payload and float(np.asarray(robot.payload.mass)) > 0:
            F = pin.SE3(np.asarray(robot.flange, float))
            pl = robot.payload
            I_i = I_i + F.act(pin.Inertia(float(np.asarray(pl.mass)), np.asarray(pl.com, float),
                                          np.asarray(pl.inertia, float)))
        model.appendBodyToJoint(jid, X.act(I_i), pin.SE3.Identity())
        model.addFrame(pin.Frame(f"dh_{i + 1}", jid, 0, X, pin.FrameType.OP_FRAME))
        joint_ids.append(jid)
        parent = jid
        placement = X
    last = joint_ids[-1]
    Xn = pin.SE3(dh_transform_np(*dh[-1][:3], dh[-1][3]))
    F = Xn * pin.SE3(np.asarray(robot.flange, float))
    model.addFrame(pin.Frame("flange", last, 0, F, pin.FrameType.OP_FRAME))
    model.addFrame(pin.Frame("sensor", last, 0, F * pin.SE3(np.asarray(robot.sensor, float)),
                             pin.FrameType.OP_FRAME))
    model.lowerPositionLimit = np.asarray(robot.q_min, float)
    model.upperPositionLimit = np.asarray(robot.q_max, float)
    return model
