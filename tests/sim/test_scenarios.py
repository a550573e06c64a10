"""The scenario sampler's random numbers: numpy threefry words against ``jax.random`` itself.

``urhrc.sim.scenarios`` computes the threefry words with numpy (outside XLA, for compile time)
and applies jax.random's float transforms to them in its jitted program. Checked here:

* the numpy words give jax.random's own split / bits / randint, bit for bit;
* the transforms on them give ``jax.random.uniform / normal / choice``, bit for bit;
* the numpy path and the ``jax.random`` fallback feed the program the same bits;
* no PRNG primitive is left in the compiled program;
* the two seeded sets of the repository (``urhrc regress``'s default set, float64, and the tuned
  gains' set, float32) are the ones the all-jax.random sampler drew: checksums recorded from it
  (commit 77405dc) before the change.
"""
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from urhrc import sim

S = sys.modules["urhrc.sim.scenarios"]        # the module (the package exports the function)
SHAPES = [(), (5, 3)]


def _kd(key):
    return np.asarray(jax.random.key_data(key), np.uint32)


@pytest.mark.parametrize("seed", [0, 7, 2**31 + 5])
def test_numpy_split_bits_randint_equal_jax(seed):
    key = jax.random.key(seed)
    ks = jax.random.split(key, 32)
    np.testing.assert_array_equal(S._np_split(_kd(key), 32), _kd(ks))
    kd = _kd(ks)                                                        # (32, 2): many keys at once
    for shp in SHAPES:
        m = int(np.prod(shp))
        w1, w2 = S._np_words(kd, m)
        for width in (32, 64):
            want = jax.vmap(lambda k, shp=shp, width=width: jax.random.bits(k, shp, f"uint{width}"))(ks)
            with jax.enable_x64(width == 64):
                got = S._combine_bits(jnp.asarray(w1), jnp.asarray(w2), width)
                np.testing.assert_array_equal(np.asarray(got).reshape(want.shape), np.asarray(want))
    for x64, dt in ((False, np.int32), (True, np.int64)):
        with jax.enable_x64(x64):
            want = jax.vmap(lambda k: jax.random.randint(k, (3,), 2, 7))(ks)
            got = S._np_randint(kd, (3,), 2, 7, jnp.zeros((), int).dtype)
        assert got.dtype == dt and want.dtype == dt
        np.testing.assert_array_equal(got, np.asarray(want))
        assert set(np.unique(got)) <= {2, 3, 4, 5, 6}


@pytest.mark.parametrize("x64", [False, True])
def test_float_transforms_equal_jax_random(x64):
    with jax.enable_x64(x64):
        dtype = jnp.zeros(()).dtype
        ks = jax.random.split(jax.random.key(3), 8)
        kd = _kd(ks)
        p = jnp.asarray([0.2, 0.5, 0.3])
        lo, hi = jnp.linspace(-3.0, 0.0, 6, dtype=dtype), jnp.linspace(0.5, 4.0, 6, dtype=dtype)
        for shp in SHAPES + [(6,)]:                                     # (6,): array bounds
            w = tuple(jnp.asarray(x.reshape((8,) + shp)) for x in S._np_words(kd, int(np.prod(shp))))
            cases = [(lambda k, shp=shp: jax.random.uniform(k, shp, dtype, -np.pi, np.pi),
                      lambda b: S._uniform_bits(b, dtype, -np.pi, np.pi)),
                     (lambda k, shp=shp: jax.random.normal(k, shp, dtype), lambda b: S._normal_bits(b, dtype)),
                     (lambda k, shp=shp: jax.random.choice(k, 3, shp, p=p), lambda b: S._choice_bits(b, p))]
            if shp == (6,):
                cases.append((lambda k: jax.random.uniform(k, (6,), dtype, lo, hi),
                              lambda b: S._uniform_bits(b, dtype, lo, hi)))
            want = jax.jit(lambda ks, cases=cases: [jax.vmap(r)(ks) for r, _ in cases])(ks)
            got = jax.jit(lambda w, cases=cases: [jax.vmap(o)(w) for _, o in cases])(w)
            for x, y in zip(got, want):
                assert x.dtype == y.dtype
                np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_numpy_path_and_jax_fallback_give_the_same_bits():
    """float32 scenarios under x64: streams of the scenario dtype draw 32 bits, those of the
    default float 64 (both widths in one row)."""
    C = 3
    with jax.enable_x64(True):
        key = jax.random.key(11)
        a = S._row_bits(S._np_split(_kd(key), 5), C)
        b = jax.jit(S._row_bits_jax, static_argnums=(1, 2, 3))(key, 5, C, jnp.dtype("float32"))
        assert sorted(a) == sorted(b)
        width = {i: 64 if kind == "f" else 32 for i, _, kind in S._STREAMS}
        for i, shp in S._stream_shapes(C):
            assert a[f"b{i}"][0].shape == (5,) + shp
            wa = S._combine_bits(*(jnp.asarray(x) for x in a[f"b{i}"]), width[i])
            wb = S._combine_bits(*b[f"b{i}"], width[i])
            np.testing.assert_array_equal(np.asarray(wa), np.asarray(wb))
        np.testing.assert_array_equal(a["link"], np.asarray(b["link"]))
        np.testing.assert_array_equal(a["noise_key"], np.asarray(b["noise_key"]))


def test_compiled_program_draws_no_random_bits():
    """The point of the numpy words: the jitted program holds no threefry (XLA:CPU compiled
    ~37 threefry loops in ~3 s before)."""
    from urhrc.model.catalog import ur10
    robot = ur10()
    tk = (robot.name, np.asarray(robot.dh).tobytes())
    sim.scenarios(jax.random.key(0), n=2, duration=1.0)                # fills the tables
    bits = S._row_bits(S._np_split(_kd(jax.random.key(0)), 4), 2)
    jaxpr = str(jax.make_jaxpr(lambda b: S._sample(
        b, n=4, duration=6.0, n_contacts=2, p_motion=(0.5, 0.5, 0.0), p_contact=0.8,
        p_profile=(1 / 3, 1 / 3, 1 / 3), p_polish=0.5, kp=5.0, dtype=jnp.dtype("float32"), table_key=tk))(bits))
    assert "threefry" not in jaxpr and "random_bits" not in jaxpr and "random_wrap" not in jaxpr
    assert "erf_inv" in jaxpr                                           # the normal draws are there


#: checksums of the all-jax.random sampler (commit 77405dc): sum over the flat array of
#: |x_j| * j (j = 1..size), per field; the integer fields whole
GOLDEN = {
    (True, 7, 12, 3.0): {
        "motion": [1, 0, 2, 1, 1, 0, 1, 1, 2, 2, 0, 1],
        "contact_link": [3, 5, 0, 2, 0, 4, 4, 6, 5, 2, 0, 0, 2, 5, 0, 5, 0, 5, 0, 4, 6, 4, 0, 4],
        "contact_profile": [1, 0, 0, 2, 2, 2, 2, 0, 0, 1, 1, 0, 0, 2, 2, 2, 1, 0, 2, 0, 0, 0, 0, 0],
        "polish_on": [1, 0, 1, 0, 1, 0, 1, 1, 0, 0, 1, 1], "key0": [1979984735, 3510182714],
        "ref_c": 2881.6556563196323, "ref_A": 5654.722126423041, "contact_point": 143.85437475341607,
        "contact_dir": 1319.3914552457036, "contact_mag": 12216.025802661607, "contact_t0": 380.5384107660384,
        "contact_rise": 40.91960876097629, "polish_t1": 164.99124671484134, "polish_dir": 314.6603015150507,
        "polish_moment": 349.53861401646515, "polish_freq": 547.7375090773742},
    (False, 0, 32, 6.0): {
        "motion": [2, 1, 2, 0, 0, 1, 2, 2, 0, 2, 0, 0, 2, 2, 2, 1, 1, 2, 1, 0, 0, 2, 0, 2, 2, 1, 1, 1, 1, 0, 2, 2],
        "polish_on": [1, 1, 0, 1, 1, 0, 1, 1, 1, 0, 0, 0, 0, 0, 1, 0, 0, 0, 1, 1, 0, 0, 0, 1, 1, 0, 1, 1, 0, 0, 0, 0],
        "key0": [1570242411, 1128754292],
        "ref_c": 22330.793228741735, "ref_A": 42727.57747423067, "contact_point": 1167.259463025679,
        "contact_dir": 9067.198391261743, "contact_mag": 84498.95322799683, "contact_t0": 4977.263476536609,
        "contact_rise": 875.2495790980756, "polish_t1": 2309.852599143982, "polish_dir": 2320.418788813986,
        "polish_moment": 2378.0887691420503, "polish_freq": 3394.4910660088062},
}


@pytest.mark.parametrize("spec", list(GOLDEN))
def test_seeded_sets_are_those_of_the_former_sampler(spec):
    x64, seed, n, duration = spec
    g = GOLDEN[spec]
    with jax.enable_x64(x64):
        s = sim.scenarios(jax.random.key(seed), n=n, duration=duration)
    # float64: the same numbers to 1e-12 (bit for bit here); float32: to its rounding
    rtol = 1e-12 if x64 else 1e-6
    for k, v in g.items():
        if k == "key0":
            assert np.asarray(s.key)[0].tolist() == v
        elif isinstance(v, list):
            assert np.asarray(getattr(s, k)).astype(int).ravel().tolist() == v, k
        else:
            x = np.abs(np.asarray(getattr(s, k), np.float64)).ravel()
            assert float((x * np.arange(1, x.size + 1)).sum()) == pytest.approx(v, rel=rtol), k
