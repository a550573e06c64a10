"""urhrc.model.kinematics.contact_torque (eq. (2), the one contact torque) against independent references:
virtual work by central differences of the contact point's position, the rotation axes of the
joints for a moment; the runtime's ``PlantDriver.contact_torque`` against MuJoCo's ``mj_jac`` on the plant."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import urhrc
from urhrc.model.kinematics import contact_torque, frame_poses, point_position

pytestmark = pytest.mark.usefixtures("x64")


def _fd_work(robot, q, link, point, force, h=1e-6):
    """``d (F . p(q)) / dq`` by central differences (virtual work of the force)."""
    out = np.zeros(robot.n)
    for j in range(robot.n):
        e = np.zeros(robot.n)
        e[j] = h
        pp = np.asarray(point_position(robot, jnp.asarray(q + e), link, jnp.asarray(point)))
        pm = np.asarray(point_position(robot, jnp.asarray(q - e), link, jnp.asarray(point)))
        out[j] = force @ (pp - pm) / (2 * h)
    return out


@pytest.mark.parametrize("link", [2, 3, 6])
def test_force_is_virtual_work(link):
    robot = urhrc.ur10()
    rng = np.random.default_rng(link)
    for _ in range(3):
        q = rng.uniform(-np.pi, np.pi, 6)
        point, force = rng.uniform(-0.2, 0.2, 3), rng.uniform(-50, 50, 3)
        got = np.asarray(contact_torque(robot, q, link, point, force))
        ref = _fd_work(robot, q, link, point, force)
        assert np.abs(got - ref).max() < 1e-6 * max(1.0, np.abs(ref).max())
        assert np.all(got[link:] == 0.0)          # joints beyond the link carry nothing


def test_moment_is_joint_axes():
    robot = urhrc.ur10e()
    q = np.array([0.3, -1.2, 1.1, -0.4, 0.7, -0.2])
    M = np.array([0.4, -1.3, 2.0])
    got = np.asarray(contact_torque(robot, q, 5, np.zeros(3), np.zeros(3), M))
    z = np.asarray(frame_poses(robot, jnp.asarray(q)))[:, :3, 2]      # z of frames 0..n, base axes
    ref = np.array([z[j] @ M if j < 5 else 0.0 for j in range(6)])    # revolute joint j turns about z_{j}
    np.testing.assert_allclose(got, ref, atol=1e-12)


def test_traced_link_under_vmap():
    robot = urhrc.ur10()
    q = jnp.asarray(np.random.default_rng(0).uniform(-1, 1, (4, 6)))
    links = jnp.array([2, 3, 4, 6])
    f = jax.jit(jax.vmap(lambda a, k: contact_torque(robot, a, k, jnp.array([0.01, 0.0, 0.05]), jnp.array([0.0, 5.0, -9.0]))))
    got = np.asarray(f(q, links))
    for i in range(4):
        ref = contact_torque(robot, q[i], int(links[i]), np.array([0.01, 0.0, 0.05]), np.array([0.0, 5.0, -9.0]))
        np.testing.assert_allclose(got[i], np.asarray(ref), atol=1e-12)


def test_plant_driver_equals_mujoco_jacobian():
    """The runtime's simulated contacts: the model's J^T [F; M] equals MuJoCo's mj_jac at the plant's state."""
    import mujoco
    from urhrc.runtime.simbackend import Contact, PlantDriver
    h = PlantDriver(noise=0.0)
    h.reset(np.array([0.1, -1.4, 1.5, -1.6, -1.5, 0.2]))
    for _ in range(3):
        h.step(np.full(6, 0.05))
    for c in (Contact(3, np.array([-0.2, 0.0, 0.05]), np.array([10.0, 0.0, -30.0])),
              Contact(0, np.array([0.0, 0.0, 0.1]), np.array([1.0, 3.0, -8.0]), np.array([0.1, 0.2, 0.3]))):
        jp, jr = np.zeros((3, 6)), np.zeros((3, 6))
        body = h.plant.body_ids[5 if c.link == 0 else c.link - 1]
        mujoco.mj_jac(h.plant.mjmodel(h.dt / h.decimation), h._d, jp, jr, h.point_world(c.link, c.point), body)
        ref = jp.T @ c.force + (0 if c.moment is None else jr.T @ c.moment)
        np.testing.assert_allclose(h.contact_torque(c), ref, atol=1e-10)
