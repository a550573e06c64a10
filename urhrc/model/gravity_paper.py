"""The paper's gravity regressor: 10 coefficients xi_1..xi_10 (eqs. (12)-(14)).

For the UR kinematic structure (alpha = [pi/2, 0, 0, pi/2, -pi/2, 0],
a1 = a4 = a5 = a6 = 0, d2 = d3 = 0) on a table (gravity along -z_0), the
gravity torques depend on the link parameters only through ten first-moment
combinations. With ``h_i = m_i c_i`` in DH frame i (payload merged into link 6)
and ``m_{k+} = m_k + ... + m_6`` these are, in our DH frames (the paper's eq. (13)
has the same structure; its sign conventions for c follow its own Fig. 3)::

    xi_1 = h_6y                 xi_2 = h_6x
    xi_3 = h_5z + h_6z + m_6 d_6      xi_4 = h_5x
    xi_5 = h_4z - h_5y + m_{5+} d_5   xi_6 = h_4x
    xi_7 = h_3y                 xi_8 = h_3x + a_3 m_{3+}
    xi_9 = h_2y                 xi_10 = h_2x + a_2 m_{2+}

[kg m]. Joint j only sees xi_1..xi_{2(7-j)}: the structural zeros that leave
30 non-vanishing extended coefficients xi_k / K_j (eq. (13)); joint 1 sees none
(g_1 = 0).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .dynamics import link_params
from .kinematics import _check_q, frame_poses
from .robot import Robot

#: number of coefficients joint j (1..6) depends on: eq. (13) structural zeros.
N_COEFFS_PER_JOINT = (0, 10, 8, 6, 4, 2)
N_EXTENDED = sum(N_COEFFS_PER_JOINT)   # 30


def check_structure(robot: Robot):
    """Raise ValueError unless the robot has the UR kinematic structure this regressor assumes."""
    dh = np.asarray(robot.dh, float)
    ok = (dh.shape == (6, 4)
          and np.allclose(dh[:, 1], [np.pi / 2, 0, 0, np.pi / 2, -np.pi / 2, 0], atol=1e-9)
          and np.allclose(dh[[0, 3, 4, 5], 0], 0, atol=1e-12) and np.allclose(dh[[1, 2], 2], 0, atol=1e-12))
    if not ok:
        raise ValueError("the paper's gravity regressor (eq. 13) needs the UR DH structure "
                         "(alpha = [pi/2, 0, 0, pi/2, -pi/2, 0], a1=a4=a5=a6=0, d2=d3=0); "
                         f"robot '{robot.name}' has dh =\n{dh}\nUse urhrc.regressor for other arms")
    g = np.asarray(robot.gravity, float)
    z0 = np.asarray(robot.base, float)[:3, 2]
    if np.linalg.norm(np.cross(g, z0)) > 1e-9 * max(np.linalg.norm(g), 1.0):
        raise ValueError("the paper's gravity regressor assumes gravity along the base z axis "
                         "(a robot on a table); this robot's base is tilted")
    return robot


def gravity_coefficients(robot: Robot, params=None):
    """The ten coefficients xi (10,) [kg m] of eq. (13) for this robot (payload included)."""
    pi = link_params(robot) if params is None else jnp.asarray(params)
    dh = jnp.asarray(robot.dh)
    a2, a3, d5, d6 = dh[1, 0], dh[2, 0], dh[4, 2], dh[5, 2]
    m = pi[:, 0]
    h = pi[:, 1:4]
    mplus = jnp.cumsum(m[::-1])[::-1]          # m_{k+}
    return jnp.stack([
        h[5, 1], h[5, 0],
        h[4, 2] + h[5, 2] + m[5] * d6, h[4, 0],
        h[3, 2] - h[4, 1] + mplus[4] * d5, h[3, 0],
        h[2, 1], h[2, 0] + a3 * mplus[2],
        h[1, 1], h[1, 0] + a2 * mplus[1],
    ])


def gravity_from_coefficients(robot: Robot, q, xi):
    """g(q) (6,) [N m] from the ten coefficients xi (10,): linear in xi."""
    q = _check_q(robot, q)
    xi = jnp.asarray(xi, q.dtype)
    th = q + jnp.asarray(robot.dh, q.dtype)[:, 3]
    c, s = jnp.cos(th), jnp.sin(th)
    x1, x2, x3, x4, x5, x6, x7, x8, x9, x10 = (xi[k] for k in range(10))
    z = jnp.zeros_like(x1)
    # First moments V_j of links j..6 about o_{j-1}, components normal to joint j's axis, frame j.
    V6 = jnp.stack([x2, x1, z])
    V5x = x4 + c[5] * x2 - s[5] * x1
    V5 = jnp.stack([V5x, z, x3])
    V4x = x6 + c[4] * V5x - s[4] * x3
    V4z = x5 - (s[5] * x2 + c[5] * x1)
    V4 = jnp.stack([V4x, z, V4z])
    V3x = x8 + c[3] * V4x + s[3] * V4z
    V3y = x7 + s[3] * V4x - c[3] * V4z
    V3 = jnp.stack([V3x, V3y, z])
    V2 = jnp.stack([x10 + c[2] * V3x - s[2] * V3y, x9 + s[2] * V3x + c[2] * V3y, z])
    T = frame_poses(robot, q)
    gam = jnp.asarray(robot.gravity, q.dtype)
    taus = [jnp.zeros_like(x1)]
    for j, V in zip(range(2, 7), (V2, V3, V4, V5, V6)):
        R, zax = T[j, :3, :3], T[j - 1, :3, 2]
        taus.append(-(R @ V) @ jnp.cross(gam, zax))        # tau_j = -gamma . (z_{j-1} x R_j V_j)
    return jnp.stack(taus)


def gravity_regressor(robot: Robot, q):
    """Y_g(q) (6, 10) of eq. (12) with ``g(q) = Y_g(q) xi`` [N m / (kg m)]."""
    q = _check_q(robot, q)
    return jax.jacfwd(lambda x: gravity_from_coefficients(robot, q, x))(jnp.zeros(10, q.dtype))


def extended_gravity_regressor(robot: Robot, q):
    """Y_g^[e](q) (6, 30) of eq. (12): block-diagonal over joints 2..6, structural zeros removed.

    ``Y_g^[e](q) @ extended_gravity_coefficients(robot) == g(q) / K`` [A].
    """
    Yg = gravity_regressor(robot, q)
    col = 0
    out = jnp.zeros((6, N_EXTENDED), Yg.dtype)
    for j, k in enumerate(N_COEFFS_PER_JOINT):
        if k:
            out = out.at[j, col:col + k].set(Yg[j, :k])
            col += k
    return out


def extended_gravity_coefficients(robot: Robot, params=None):
    """pi_g^[e] (30,) [A]: ``xi_k / K_j`` for joint j = 2..6, k = 1..N_j (eq. (13))."""
    xi = gravity_coefficients(robot, params)
    K = jnp.asarray(robot.drive_gain)
    return jnp.concatenate([xi[:k] / K[j] for j, k in enumerate(N_COEFFS_PER_JOINT) if k])


def extended_labels():
    """Names of the 30 extended coefficients, e.g. ``'xi_3/K_2'`` (Table 1's rows)."""
    return [f"xi_{k + 1}/K_{j + 1}" for j, n in enumerate(N_COEFFS_PER_JOINT) for k in range(n)]
