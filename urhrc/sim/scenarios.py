"""Random, labelled contact scenarios for the simulated UR (batched pytrees, built with jax.random).

A :class:`Scenario` is a pytree of arrays with a leading batch axis ``B`` (one row per
simulated robot) plus a static ``duration`` [s]. Each row holds

* a **motion reference** ``q_ref(t) = c + sum_k A_k sin(w_k t + phi_k)`` (per joint, ``K``
  components): holding a pose (``A = 0``, the polishing phase), the paper's sinusoid of
  Section 4 (``-pi/2 + pi/4 sin(pi t/20)`` on joints 2, 4, ``pi/4 sin(pi t/20)`` on 1, 3, 5, 6)
  or a random smooth trajectory; the initial state is ``(q_ref(0), qd_ref(0))``;
* up to ``C`` **body contacts** (``contact_*`` fields), one after the other (never
  overlapping), each on link 2..6 at a point on that link's capsule surface
  (:data:`urhrc.model.mujoco_model.LINK_RADIUS`), given in DH frame ``link``
  coordinates, pushing along a direction fixed in that frame (pointing into the surface),
  magnitude 5-80 N, with an impulse (50-200 ms), ramp or sustained-push (2-4 s) profile;
* a **polishing wrench** on the held part (``polish_*``): force ~20 N with peaks to 35 N in
  a random world direction, a random moment, applied at a point fixed in the flange frame
  during a time window.

Per-sample functions (single row, jittable): :func:`reference`, :func:`load_at`.
"""
from __future__ import annotations

import dataclasses
import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..model.catalog import ur10
from ..model.kinematics import dh_transform
from ..model.mujoco_model import LINK_RADIUS
from ..model.robot import Robot

#: motion codes
HOLD, SINUSOID, RANDOM = 0, 1, 2
#: contact profile codes
IMPULSE, RAMP, SUSTAINED = 0, 1, 2
MOTIONS = {"hold": HOLD, "sinusoid": SINUSOID, "random": RANDOM}
PROFILES = {"impulse": IMPULSE, "ramp": RAMP, "sustained": SUSTAINED}

#: the paper's sinusoid (Section 4): offsets and amplitude/frequency
PAPER_SINE_OFFSET = np.array([0.0, -np.pi / 2, 0.0, -np.pi / 2, 0.0, 0.0])
PAPER_SINE_AMP = np.pi / 4
PAPER_SINE_W = np.pi / 20


class Load(NamedTuple):
    """External loads acting during one physics step (single robot).

    Attributes:
      contact: () bool, a body contact is active.
      link: () int, link 1..n it acts on (0: none).
      point: (3,) contact point in DH frame ``link`` [m].
      force_local: (3,) force in DH frame ``link`` axes [N] (moves with the link).
      force_world: (3,) force in world axes [N] (added to the rotated local force).
      polishing: () bool, the polishing wrench is active.
      ee_point: (3,) where the polishing force acts, flange frame [m].
      ee_force: (3,) polishing force, world axes [N].
      ee_moment: (3,) polishing moment, world axes [N m].
    """

    contact: Any
    link: Any
    point: Any
    force_local: Any
    force_world: Any
    polishing: Any
    ee_point: Any
    ee_force: Any
    ee_moment: Any

    @staticmethod
    def none(dtype=jnp.float32) -> "Load":
        z = jnp.zeros(3, dtype)
        return Load(contact=jnp.asarray(False), link=jnp.asarray(0, jnp.int32), point=z, force_local=z,
                    force_world=z, polishing=jnp.asarray(False), ee_point=z, ee_force=z, ee_moment=z)


@functools.partial(jax.tree_util.register_dataclass,
                   data_fields=["index", "key", "motion", "ref_c", "ref_A", "ref_w", "ref_phi", "kp",
                                "contact_link", "contact_point", "contact_dir", "contact_mag",
                                "contact_profile", "contact_t0", "contact_rise", "contact_hold",
                                "contact_fall", "polish_on", "polish_t0", "polish_t1", "polish_point",
                                "polish_dir", "polish_base", "polish_amp", "polish_freq", "polish_phase",
                                "polish_moment"],
                   meta_fields=["duration"])
@dataclasses.dataclass(frozen=True)
class Scenario:
    """A batch of labelled scenarios (all arrays with leading batch axis B; see module doc).

    Attributes (B = batch, K = sinusoid components, C = contact slots):
      index: (B,) int32 row number (lets a per-scenario controller factory pick its data).
      key: (B, 2) uint32 raw PRNG key data for the sensor noise of this row.
      motion: (B,) int32 motion code (0 hold, 1 paper sinusoid, 2 random smooth).
      ref_c, ref_A, ref_w, ref_phi: (B, 6), (B, 6, K) x3 reference parameters.
      kp: (B,) position gain [1/s] of the default tracking controller.
      contact_link: (B, C) int32 link 2..6 (0: unused slot).
      contact_point: (B, C, 3) point in DH frame ``link`` [m]; contact_dir: (B, C, 3) unit
        direction in DH frame ``link`` axes; contact_mag: (B, C) peak force [N].
      contact_profile: (B, C) int32 (0 impulse, 1 ramp, 2 sustained); contact_t0, rise,
        hold, fall: (B, C) start time and phase lengths [s].
      polish_on: (B,) bool; polish_t0, polish_t1: (B,) window [s]; polish_point: (B, 3)
        flange frame [m]; polish_dir: (B, 3) world unit direction; polish_base: (B,) mean force
        [N]; polish_amp, polish_freq, polish_phase: (B, 2) fluctuation [N], [Hz], [rad];
        polish_moment: (B, 3) world moment at the mean force [N m].
      duration: static float, simulated time [s].
    """

    index: Any
    key: Any
    motion: Any
    ref_c: Any
    ref_A: Any
    ref_w: Any
    ref_phi: Any
    kp: Any
    contact_link: Any
    contact_point: Any
    contact_dir: Any
    contact_mag: Any
    contact_profile: Any
    contact_t0: Any
    contact_rise: Any
    contact_hold: Any
    contact_fall: Any
    polish_on: Any
    polish_t0: Any
    polish_t1: Any
    polish_point: Any
    polish_dir: Any
    polish_base: Any
    polish_amp: Any
    polish_freq: Any
    polish_phase: Any
    polish_moment: Any
    duration: float = 1.0

    @property
    def n(self) -> int:
        """Batch size B."""
        return int(np.shape(self.index)[0])

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i) -> "Scenario":
        """Rows ``i`` (int: keeps a batch axis of 1; slice or index array)."""
        if isinstance(i, (int, np.integer)):
            i = slice(int(i), int(i) + 1)
        return jax.tree_util.tree_map(lambda x: x[i], self)

    def replace(self, **kw) -> "Scenario":
        return dataclasses.replace(self, **kw)

    @property
    def q0(self):
        """(B, 6) initial joint positions q_ref(0)."""
        return jax.vmap(lambda s: reference(s, 0.0)[0])(self)

    @property
    def qd0(self):
        """(B, 6) initial joint velocities qd_ref(0)."""
        return jax.vmap(lambda s: reference(s, 0.0)[1])(self)


# ---------------------------------------------------------------- per-sample evaluation
def reference(s: Scenario, t):
    """Reference ``(q_ref, qd_ref, qdd_ref)`` (each (6,)) of one scenario row at time ``t``."""
    t = jnp.asarray(t, s.ref_c.dtype)
    arg = s.ref_w * t + s.ref_phi
    q = s.ref_c + jnp.sum(s.ref_A * jnp.sin(arg), -1)
    qd = jnp.sum(s.ref_A * s.ref_w * jnp.cos(arg), -1)
    qdd = -jnp.sum(s.ref_A * s.ref_w ** 2 * jnp.sin(arg), -1)
    return q, qd, qdd


def _edge(x):
    x = jnp.clip(x, 0.0, 1.0)
    return 0.5 - 0.5 * jnp.cos(jnp.pi * x)


def envelope(profile, t0, rise, hold, fall, t):
    """Contact force profile in [0, 1] at time t (smooth edges; the ramp rises linearly)."""
    tau = t - t0
    up = jnp.where(profile == RAMP, jnp.clip(tau / rise, 0.0, 1.0), _edge(tau / rise))
    down = _edge((tau - rise - hold) / fall)
    return jnp.where((tau >= 0) & (tau <= rise + hold + fall), up * (1.0 - down), 0.0)


def load_at(s: Scenario, t) -> Load:
    """The external loads of one scenario row at time ``t``."""
    dtype = s.ref_c.dtype
    t = jnp.asarray(t, dtype)
    env = envelope(s.contact_profile, s.contact_t0, s.contact_rise, s.contact_hold, s.contact_fall, t)
    env = jnp.where(s.contact_link > 0, env, 0.0)                       # (C,)
    active = env > 0
    slot = jnp.argmax(env)                                              # slots never overlap
    on = jnp.any(active)
    link = jnp.where(on, s.contact_link[slot], 0).astype(jnp.int32)
    f_local = jnp.where(on, s.contact_dir[slot] * s.contact_mag[slot] * env[slot], 0.0)
    # polishing: mean force plus two sinusoidal fluctuations, clipped to [0, 35] N
    mag = s.polish_base + jnp.sum(s.polish_amp * jnp.sin(2 * jnp.pi * s.polish_freq * t + s.polish_phase))
    mag = jnp.clip(mag, 0.0, 35.0)
    w = _edge((t - s.polish_t0) / 0.2) * (1.0 - _edge((t - s.polish_t1) / 0.2))
    w = jnp.where(s.polish_on, w, 0.0)
    scale = jnp.where(s.polish_base > 0, mag / jnp.maximum(s.polish_base, 1e-9), 0.0)
    return Load(contact=on, link=link, point=jnp.where(on, s.contact_point[slot], 0.0),
                force_local=f_local, force_world=jnp.zeros(3, dtype), polishing=w > 0,
                ee_point=s.polish_point, ee_force=w * mag * s.polish_dir,
                ee_moment=w * scale * s.polish_moment)


# ---------------------------------------------------------------- capsule geometry
def capsule_table(robot: Robot, link_radius=LINK_RADIUS):
    """Per link 1..6: the link-axis capsule segments of :mod:`urhrc.model.mujoco_model`.

    Returns numpy arrays ``(seg_a (6, 2, 3), seg_b (6, 2, 3), seg_r (6, 2), R (6, 3, 3), p (6, 3))``:
    segment end points and radii in body ``link{k}`` coordinates (index 0: the joint-axis
    capsule, 1: the capsule along the link to the next frame, radius 0 if absent) and the
    pose ``(R, p)`` of DH frame k in that body frame.
    """
    dh = np.asarray(robot.dh, float)
    n = robot.n
    A = np.zeros((n, 2, 3)); Bp = np.zeros((n, 2, 3)); Rr = np.zeros((n, 2))
    Rs = np.zeros((n, 3, 3)); ps = np.zeros((n, 3))
    for i in range(n):
        X = dh_transform(*(float(v) for v in dh[i]), xp=np)
        r = float(link_radius[i % len(link_radius)])
        p = X[:3, 3]
        segs = [(np.zeros(3), np.array([0, 0, X[2, 3]])), (np.array([0, 0, X[2, 3]]), p)]
        # choose the longest link segment as the contact surface; the joint housing as the other
        lens = [np.linalg.norm(b - a) for a, b in segs]
        k = int(np.argmax(lens))
        A[i, 0], Bp[i, 0], Rr[i, 0] = [0, 0, -r], [0, 0, r], r
        if lens[k] > 1e-3:
            A[i, 1], Bp[i, 1], Rr[i, 1] = segs[k][0], segs[k][1], 0.8 * r
        Rs[i], ps[i] = X[:3, :3], p
    return A, Bp, Rr, Rs, ps


def _unit(v):
    return v / jnp.linalg.norm(v)


def _perp_basis(axis):
    a = _unit(axis)
    helper = jnp.where(jnp.abs(a[0]) < 0.9, jnp.array([1.0, 0, 0]), jnp.array([0, 1.0, 0]))
    u = _unit(jnp.cross(a, helper))
    return a, u, jnp.cross(a, u)


# ---------------------------------------------------------------- random bits (numpy threefry)
# ``scenarios`` draws its numbers exactly as ``jax.random`` does (threefry2x32 keys, partitionable
# counters), but computes the threefry words with numpy, outside XLA: XLA's CPU backend compiled
# each of a row's ~40 threefry calls into its own loop of kernels, ~3 s of compile time on
# 2 cores for ~2 ms of run time. The words are integers, hence exact; everything after them
# (combining the words, jax.random's float transforms, the scenario arithmetic) stays in the
# jitted program op for op, so a seed still gives the same scenarios bit for bit
# (tests/sim/test_scenarios.py; XLA:CPU contracts a multiply and an add of one kernel into an
# FMA or not depending on the kernel's exact form, so even a rewrite of the same arithmetic can
# move a result by an ulp). Keys of another PRNG, the non-partitionable threefry, or traced keys
# take the jax.random path (:func:`_row_bits_jax`): the same bits into the same program, though
# there a float32 result may differ by an ulp from what the all-jax.random sampler gave (its
# kernels had another form; seen on polish_t1).
_ROT = ((13, 15, 26, 6), (17, 29, 16, 24))
#: per stream ``ks[i]`` of a row (i = 0..30; 6 is the randint, 31 the noise key): the shape of
#: its draw ("C": contact slots) and its dtype ("f": JAX's default float, "d": the scenario's)
_STREAMS = ((0, (), "f"), (1, (6,), "d"), (2, (6, 3), "d"), (3, (6, 3), "d"), (4, (6, 3), "d"),
            (5, ("C",), "f"), (7, ("C",), "f"), (8, ("C",), "d"), (9, ("C",), "d"), (10, ("C", 3), "d"),
            (11, ("C",), "d"), (12, ("C",), "f"), (13, ("C",), "d"), (14, ("C",), "d"), (15, ("C",), "d"),
            (16, ("C",), "d"), (17, ("C",), "d"), (18, ("C",), "d"), (19, ("C",), "d"), (20, ("C",), "d"),
            (21, (), "f"), (22, (), "d"), (23, (), "d"), (24, (3,), "d"), (25, (3,), "d"), (26, (), "d"),
            (27, (2,), "d"), (28, (2,), "d"), (29, (2,), "d"), (30, (3,), "d"))


def _stream_shapes(C: int):
    """[(stream i, draw shape)] of a row with C contact slots."""
    return [(i, tuple(C if d == "C" else d for d in shp)) for i, shp, _ in _STREAMS]


def _threefry2x32(k1, k2, x1, x2):
    """Threefry-2x32 (20 rounds) of counters ``(x1, x2)`` under key ``(k1, k2)``: uint32 numpy
    arrays that broadcast; the hash of ``jax.random``'s ``threefry2x32_p``."""
    ks = (k1, k2, k1 ^ k2 ^ np.uint32(0x1BD11BDA))
    x0, x1 = np.broadcast_arrays(x1 + ks[0], x2 + ks[1])
    x0, x1 = x0.copy(), x1.copy()
    for i in range(5):
        for r in _ROT[i % 2]:
            x0 += x1
            x1 = x0 ^ ((x1 << np.uint32(r)) | (x1 >> np.uint32(32 - r)))
        x0 += ks[(i + 1) % 3]
        x1 += ks[(i + 2) % 3] + np.uint32(i + 1)
    return x0, x1


def _np_split(kd, num: int):
    """``jax.random.split`` of raw key data ``kd`` (..., 2) uint32 into ``num``: (..., num, 2)."""
    lo = np.arange(num, dtype=np.uint32)
    return np.stack(_threefry2x32(kd[..., 0, None], kd[..., 1, None], np.zeros_like(lo), lo), -1)


def _np_words(kd, size: int):
    """The two threefry words (..., size) uint32 behind ``jax.random.bits(key, shape)`` of every
    key ``kd`` (..., 2), ``size = prod(shape)`` (row-major counters 0..size-1)."""
    c = np.arange(size, dtype=np.uint64)
    return _threefry2x32(kd[..., 0, None], kd[..., 1, None], (c >> np.uint64(32)).astype(np.uint32),
                         c.astype(np.uint32))


def _combine_bits(b1, b2, width: int):
    """``width``-bit random bits from the two threefry words (jax's partitionable threefry)."""
    if width == 64:
        u = jnp.dtype("uint64")
        return jax.lax.shift_left(jax.lax.convert_element_type(b1, u), jnp.asarray(32, u)) \
            | jax.lax.convert_element_type(b2, u)
    if width == 32:
        return b1 ^ b2
    return jax.lax.convert_element_type(b1 ^ b2, jnp.dtype(f"uint{width}"))


def _float_bits(dtype):
    """(bits drawn, unsigned container width) of ``jax.random.uniform`` for a float ``dtype``."""
    fi = jnp.finfo(dtype)
    return (8 if fi.nmant < 8 else fi.bits), fi.bits


@functools.partial(jax.jit, static_argnames=("dtype",))
def _uniform_bits(bits, dtype, minval, maxval):
    """``jax.random.uniform(key, shape, dtype, minval, maxval)`` from the key's two threefry words
    ``bits`` (each ``shape`` uint32); jax.random's own transform, op for op (and, like it, a jit)."""
    rng_bits, nbits = _float_bits(dtype)
    udt = jnp.dtype(f"uint{nbits}")
    nmant = jnp.finfo(dtype).nmant
    bits = _combine_bits(*bits, rng_bits)
    minval = jax.lax.broadcast_to_rank(jax.lax.convert_element_type(minval, dtype), bits.ndim)
    maxval = jax.lax.broadcast_to_rank(jax.lax.convert_element_type(maxval, dtype), bits.ndim)
    bits = jax.lax.convert_element_type(bits, udt)
    fb = jax.lax.shift_right_logical(bits, jnp.array(rng_bits - nmant, udt))
    fb = jax.lax.bitwise_or(fb, jnp.asarray(np.array(1.0, dtype).view(udt), dtype=udt))
    floats = jax.lax.bitcast_convert_type(fb, dtype) - jnp.array(1.0, dtype)
    return jax.lax.max(minval, floats * (maxval - minval) + minval)


@functools.partial(jax.jit, static_argnames=("dtype",))
def _normal_bits(bits, dtype):
    """``jax.random.normal(key, shape, dtype)`` from the key's two threefry words ``bits``."""
    lo = np.nextafter(np.array(-1.0, dtype), np.array(0.0, dtype), dtype=dtype)
    u = _uniform_bits(bits, dtype, lo, np.array(1.0, dtype))
    return jax.lax.mul(np.array(np.sqrt(2), dtype), jax.lax.erf_inv(u))


def _choice_bits(bits, p):
    """``jax.random.choice(key, len(p), shape, p=p)`` from the key's two threefry words ``bits``."""
    p_cuml = jnp.cumsum(p)
    r = p_cuml[-1] * (1 - _uniform_bits(bits, p_cuml.dtype, 0.0, 1.0))
    return jnp.searchsorted(p_cuml, r).astype(int)


def _np_randint(kd, shape, lo: int, hi: int, dtype):
    """``jax.random.randint(key, shape, lo, hi, dtype)`` of every key ``kd`` (..., 2) (numpy)."""
    nbits = jnp.iinfo(dtype).bits
    udt = np.dtype(f"uint{nbits}")
    k = _np_split(kd, 2)
    size = int(np.prod(shape, dtype=np.int64))
    hb, lb = [], []
    for j, out in ((0, hb), (1, lb)):
        b1, b2 = _np_words(k[..., j, :], size)
        b = (b1.astype(np.uint64) << np.uint64(32)) | b2.astype(np.uint64) if nbits == 64 else (b1 ^ b2).astype(udt)
        out.append(b.reshape(kd.shape[:-1] + tuple(shape)))
    span = udt.type(max(hi - lo, 1))
    mult = udt.type(2 ** (nbits // 2)) % span
    mult = (mult * mult) % span
    off = ((hb[0] % span) * mult + lb[0] % span) % span
    return (lo + off.astype(np.int64)).astype(dtype)


def _row_bits(kd, C: int):
    """The random bits of every scenario row (numpy), by stream ``ks = split(row key, 32)``.

    Args:
      kd: (B, 2) uint32 row keys (``split(key, B)``); C: contact slots.

    Returns:
      dict with leading axis B: ``b{i}`` the pair of threefry words (uint32, shape of the draw)
      of stream i, ``link`` (B, C) the randint of stream 6, ``noise_key`` (B, 2) uint32 stream 31.
    """
    ks = _np_split(kd, 32)                                              # (B, 32, 2)
    streams = _stream_shapes(C)
    sizes = [int(np.prod(shp, dtype=np.int64)) for _, shp in streams]
    sid = np.repeat([i for i, _ in streams], sizes)                    # one threefry call for all
    cnt = np.concatenate([np.arange(m, dtype=np.uint32) for m in sizes])
    w1, w2 = _threefry2x32(ks[:, sid, 0], ks[:, sid, 1], np.zeros_like(cnt), cnt)
    out, o, B = {}, 0, kd.shape[0]
    for (i, shp), m in zip(streams, sizes):
        out[f"b{i}"] = (w1[:, o:o + m].reshape((B,) + shp), w2[:, o:o + m].reshape((B,) + shp))
        o += m
    out["link"] = _np_randint(ks[:, 6], (C,), 2, 7, jnp.zeros((), int).dtype)
    out["noise_key"] = ks[:, 31]
    return out


def _row_bits_jax(key, n: int, C: int, dtype):
    """:func:`_row_bits` with ``jax.random`` (any PRNG and config, traced keys): the same dict,
    each stream's bits given as words that :func:`_combine_bits` turns back into them (a
    scenario ``dtype``)."""
    ks = jax.vmap(lambda k: jax.random.split(k, 32))(jax.random.split(key, n))
    width = {"d": _float_bits(dtype)[0], "f": _float_bits(jnp.zeros(()).dtype)[0]}
    out = {}
    for (i, shp), (_, _, kind) in zip(_stream_shapes(C), _STREAMS):
        w = width[kind]
        b = jax.vmap(lambda k, shp=shp, w=w: jax.random.bits(k, shp, jnp.dtype(f"uint{w}")))(ks[:, i])
        if w == 64:
            out[f"b{i}"] = ((b >> 32).astype(jnp.uint32), (b & 0xFFFFFFFF).astype(jnp.uint32))
        else:
            out[f"b{i}"] = (b.astype(jnp.uint32), jnp.zeros(b.shape, jnp.uint32))
    out["link"] = jax.vmap(lambda k: jax.random.randint(k, (C,), 2, 7))(ks[:, 6])
    out["noise_key"] = jax.random.key_data(ks[:, 31])
    return out


def _sample_one(b, index, *, duration, table, n_contacts, p_motion, p_contact, p_profile, p_polish,
                kp, q_lo, q_hi, qd_max, dtype):
    A_tab, B_tab, R_tab, Rdh, pdh = table
    fdt = jnp.zeros(()).dtype
    K = 3

    def uni(i, lo=0.0, hi=1.0, dt=dtype):
        return _uniform_bits(b[f"b{i}"], dt, lo, hi)
    # ---- motion
    motion = _choice_bits(b["b0"], p_motion).astype(jnp.int32)
    pose = uni(1, q_lo, q_hi)
    w = uni(2, 0.3, 1.5)
    A = uni(3, 0.0, 1.0)
    A = A * (0.6 * qd_max[:, None] / jnp.maximum(jnp.sum(A * w, -1, keepdims=True), 1e-6))
    A = jnp.minimum(A, 0.5)
    phi = uni(4, -jnp.pi, jnp.pi)
    c_rand = pose - jnp.sum(A * jnp.sin(phi), -1)
    A_sin = jnp.zeros((6, K), dtype).at[:, 0].set(PAPER_SINE_AMP)
    w_sin = jnp.full((6, K), PAPER_SINE_W, dtype)
    ref_c = jnp.select([motion == HOLD, motion == SINUSOID], [pose, jnp.asarray(PAPER_SINE_OFFSET, dtype)], c_rand)
    ref_A = jnp.select([motion == HOLD, motion == SINUSOID], [jnp.zeros((6, K), dtype), A_sin], A)
    ref_w = jnp.where(motion == SINUSOID, w_sin, w)
    ref_phi = jnp.where(motion == RANDOM, phi, 0.0)
    # ---- body contacts: slot c lives in [c, c+1) * duration / C
    C = n_contacts
    slot_len = duration / C
    used = uni(5, dt=fdt) < p_contact
    link = b["link"]
    link = jnp.where(used, link, 0).astype(jnp.int32)
    li = jnp.clip(link - 1, 0, 5)
    seg = (uni(7, dt=fdt) < 0.8).astype(jnp.int32)                     # mostly the long capsule
    seg = jnp.where(R_tab[li, 1] > 0, seg, 0)
    a0, a1, r = A_tab[li, seg], B_tab[li, seg], R_tab[li, seg]
    s_along = uni(8, 0.1, 0.9)
    ang = uni(9, -jnp.pi, jnp.pi)

    def surface(a0, a1, r, s, th):
        ax, u, v = _perp_basis(a1 - a0)
        nrm = jnp.cos(th) * u + jnp.sin(th) * v
        return a0 + s * (a1 - a0) + r * nrm, nrm
    pb, nb = jax.vmap(surface)(a0, a1, r, s_along, ang)                 # body frame
    R, p = Rdh[li], pdh[li]
    point = jnp.einsum("cji,cj->ci", R, pb - p)                         # DH frame k = R^T (pb - p)
    normal = jnp.einsum("cji,cj->ci", R, nb)
    d = _normal_bits(b["b10"], dtype)
    d = d / jnp.linalg.norm(d, axis=-1, keepdims=True)
    d = jnp.where(jnp.sum(d * normal, -1, keepdims=True) > 0, -d, d)   # push into the surface
    mag = uni(11, 5.0, 80.0)
    prof = _choice_bits(b["b12"], p_profile).astype(jnp.int32)
    w_imp = uni(13, 0.05, 0.2)
    rise = jnp.select([prof == IMPULSE, prof == RAMP], [w_imp / 2, uni(14, 0.3, 1.5)], uni(15, 0.1, 0.3))
    hold = jnp.select([prof == IMPULSE, prof == RAMP], [jnp.zeros((C,), dtype), uni(16, 0.0, 0.5)],
                      uni(17, 2.0, 4.0))
    fall = jnp.select([prof == IMPULSE, prof == RAMP], [w_imp / 2, uni(18, 0.05, 0.2)], uni(19, 0.1, 0.3))
    total = rise + hold + fall
    # squeeze a profile that does not fit its slot
    fit = jnp.minimum(1.0, 0.9 * slot_len / total)
    rise, hold, fall, total = rise * fit, hold * fit, fall * fit, total * fit
    start = jnp.arange(C, dtype=dtype) * slot_len
    t0 = start + uni(20) * jnp.maximum(slot_len - total, 0.0)
    # ---- polishing on the held part
    pol = uni(21, dt=fdt) < p_polish
    pt0 = uni(22, 0.0, 0.3) * duration
    pt1 = pt0 + uni(23, 0.4, 0.7) * duration
    ppoint = jnp.array([0.0, 0.0, 0.1], dtype) + uni(24, -0.05, 0.05)
    pdir = _normal_bits(b["b25"], dtype)
    pdir = pdir / jnp.linalg.norm(pdir)
    pbase = uni(26, 15.0, 25.0)
    pamp = uni(27, 0.0, 6.0)
    pfreq = uni(28, 0.3, 3.0)
    pphase = uni(29, -jnp.pi, jnp.pi)
    pmom = _normal_bits(b["b30"], dtype) * 0.7
    return dict(index=index, key=b["noise_key"], motion=motion, ref_c=ref_c, ref_A=ref_A, ref_w=ref_w,
                ref_phi=ref_phi, kp=jnp.asarray(kp, dtype), contact_link=link, contact_point=point,
                contact_dir=d, contact_mag=mag, contact_profile=prof, contact_t0=t0,
                contact_rise=rise, contact_hold=hold, contact_fall=fall, polish_on=pol,
                polish_t0=pt0, polish_t1=pt1, polish_point=ppoint, polish_dir=pdir, polish_base=pbase,
                polish_amp=pamp, polish_freq=pfreq, polish_phase=pphase, polish_moment=pmom)


def _probs(name, spec, codes):
    if isinstance(spec, str):
        spec = (spec,)
    if isinstance(spec, dict):
        bad = set(spec) - set(codes)
        if bad:
            raise ValueError(f"scenarios: unknown {name} {sorted(bad)}; known: {list(codes)}")
        p = np.array([float(spec.get(k, 0.0)) for k in codes])
    else:
        bad = [k for k in spec if k not in codes]
        if bad:
            raise ValueError(f"scenarios: unknown {name} {bad}; known: {list(codes)}")
        p = np.array([1.0 if k in spec else 0.0 for k in codes])
    if np.any(p < 0) or p.sum() <= 0:
        raise ValueError(f"scenarios: {name} probabilities must be >= 0 and not all zero; got {p}")
    return tuple(p / p.sum())


@functools.partial(jax.jit, static_argnames=("n", "duration", "n_contacts", "p_motion", "p_contact",
                                              "p_profile", "p_polish", "kp", "dtype", "table_key"))
def _sample(bits, *, n, duration, n_contacts, p_motion, p_contact, p_profile, p_polish, kp, dtype,
            table_key):
    table, lo, hi, qdm = _TABLES[table_key]
    table = tuple(jnp.asarray(x, dtype) for x in table)
    f = functools.partial(_sample_one, duration=duration, table=table, n_contacts=n_contacts,
                          p_motion=jnp.asarray(p_motion), p_contact=p_contact,
                          p_profile=jnp.asarray(p_profile), p_polish=p_polish, kp=kp,
                          q_lo=jnp.asarray(lo, dtype), q_hi=jnp.asarray(hi, dtype),
                          qd_max=jnp.asarray(qdm, dtype), dtype=dtype)
    return jax.vmap(f)(bits, jnp.arange(n, dtype=jnp.int32))


_TABLES: dict = {}

#: joint ranges of random poses: a workspace in front of the robot, elbow bent
_POSE_LO = np.array([-np.pi, -2.6, -2.5, -np.pi, -np.pi, -np.pi])
_POSE_HI = np.array([np.pi, -0.5, 2.5, np.pi, np.pi, np.pi])


def _typed_key(key):
    if isinstance(key, (int, np.integer)):
        return jax.random.key(int(key))
    if hasattr(key, "dtype") and jax.dtypes.issubdtype(key.dtype, jax.dtypes.prng_key):
        return key
    return jax.random.wrap_key_data(jnp.asarray(key, jnp.uint32))


def scenarios(key, n: int = 256, duration: float = 10.0, *, robot: Robot | None = None,
              motions=("hold", "sinusoid", "random"), n_contacts: int = 2, p_contact: float = 0.8,
              profiles=("impulse", "ramp", "sustained"), p_polish: float = 0.5, kp: float = 5.0,
              dtype=None) -> Scenario:
    """``n`` random labelled scenarios of ``duration`` seconds (see the module docstring).

    Args:
      key: a ``jax.random`` key (typed or raw).
      n: batch size (int >= 1).
      duration: simulated time [s] (> 0).
      robot: geometry source for the contact points (default ``urhrc.ur10()``).
      motions: names (equal odds) or a dict name -> probability, from "hold", "sinusoid", "random".
      n_contacts: contact slots per scenario (sequential, non-overlapping), >= 0.
      p_contact: probability that a slot holds a contact.
      profiles: names or dict of probabilities from "impulse", "ramp", "sustained".
      p_polish: probability of a polishing window on the held part.
      kp: position gain [1/s] of the default tracking controller.
      dtype: float dtype (default: JAX's default float).

    Returns:
      :class:`Scenario` with batch axis ``n``.

    Raises:
      ValueError naming the bad argument.
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"scenarios: n must be an int >= 1, got {n!r}")
    if not np.isfinite(duration) or duration <= 0:
        raise ValueError(f"scenarios: duration must be > 0 [s], got {duration!r}")
    if not isinstance(n_contacts, (int, np.integer)) or n_contacts < 0:
        raise ValueError(f"scenarios: n_contacts must be an int >= 0, got {n_contacts!r}")
    for nm, v in (("p_contact", p_contact), ("p_polish", p_polish)):
        if not 0.0 <= float(v) <= 1.0:
            raise ValueError(f"scenarios: {nm} must be in [0, 1], got {v!r}")
    if kp < 0:
        raise ValueError(f"scenarios: kp must be >= 0 [1/s], got {kp!r}")
    robot = ur10() if robot is None else robot
    dtype = jnp.zeros(()).dtype if dtype is None else jnp.dtype(dtype)
    tk = (robot.name, np.asarray(robot.dh).tobytes())
    if tk not in _TABLES:
        _TABLES[tk] = (capsule_table(robot), _POSE_LO, _POSE_HI, np.asarray(robot.qd_max, float))
    key = _typed_key(key)
    nc = max(int(n_contacts), 1)
    if (isinstance(key, jax.core.Tracer) or str(jax.random.key_impl(key)) != "threefry2x32"
            or not jax.config.jax_threefry_partitionable):
        bits = _row_bits_jax(key, int(n), nc, dtype)
    else:
        bits = _row_bits(_np_split(np.asarray(jax.random.key_data(key), np.uint32), int(n)), nc)
    out = _sample(bits, n=int(n), duration=float(duration), n_contacts=nc,
                  p_motion=_probs("motions", motions, MOTIONS),
                  p_contact=float(p_contact) if n_contacts > 0 else 0.0,
                  p_profile=_probs("profiles", profiles, PROFILES), p_polish=float(p_polish),
                  kp=float(kp), dtype=dtype, table_key=tk)
    return Scenario(**out, duration=float(duration))


def quiet(q0, duration: float, *, qd0=None, kp: float = 5.0, seed: int = 0, dtype=None) -> Scenario:
    """Scenarios holding the poses ``q0`` (B, 6) with no contact and no polishing.

    A starting point for custom scenarios (``.replace(ref_A=..., contact_link=...)``).
    """
    q0 = np.atleast_2d(np.asarray(q0, float))
    if q0.ndim != 2 or q0.shape[1] != 6:
        raise ValueError(f"quiet: q0 must have shape (B, 6), got {q0.shape}")
    if not np.isfinite(duration) or duration <= 0:
        raise ValueError(f"quiet: duration must be > 0 [s], got {duration!r}")
    dtype = jnp.zeros(()).dtype if dtype is None else jnp.dtype(dtype)
    B = q0.shape[0]
    K = 3
    z = lambda *s: jnp.zeros(s, dtype)  # noqa: E731
    keys = jax.random.key_data(jax.random.split(jax.random.key(seed), B))
    return Scenario(
        index=jnp.arange(B, dtype=jnp.int32), key=keys, motion=jnp.zeros(B, jnp.int32),
        ref_c=jnp.asarray(q0, dtype), ref_A=z(B, 6, K), ref_w=jnp.ones((B, 6, K), dtype), ref_phi=z(B, 6, K),
        kp=jnp.full(B, kp, dtype), contact_link=jnp.zeros((B, 1), jnp.int32), contact_point=z(B, 1, 3),
        contact_dir=z(B, 1, 3).at[..., 2].set(1.0), contact_mag=z(B, 1),
        contact_profile=jnp.zeros((B, 1), jnp.int32), contact_t0=z(B, 1), contact_rise=jnp.ones((B, 1), dtype),
        contact_hold=z(B, 1), contact_fall=jnp.ones((B, 1), dtype), polish_on=jnp.zeros(B, bool),
        polish_t0=z(B), polish_t1=z(B), polish_point=z(B, 3), polish_dir=z(B, 3).at[:, 2].set(1.0),
        polish_base=z(B), polish_amp=z(B, 2), polish_freq=jnp.ones((B, 2), dtype), polish_phase=z(B, 2),
        polish_moment=z(B, 3), duration=float(duration))
