"""The unrolled small reductions of quadctl._jax equal NumPy's, and all_finite catches every NaN/inf."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import quadctl  # noqa: F401  (float64)
from quadctl._jax import all_finite, all_finite_once, once, small_max, small_min, small_norm, small_sum


@pytest.mark.parametrize("shape, axis", [((7, 3), 0), ((3, 7), 1), ((4, 3, 3), -1), ((5,), 0), ((2, 4, 6), 1)])
def test_small_reductions_match_numpy(shape: tuple[int, ...], axis: int) -> None:
    a = np.random.default_rng(0).normal(size=shape)
    np.testing.assert_allclose(small_sum(a, axis), a.sum(axis), rtol=1e-14, atol=1e-14)
    np.testing.assert_array_equal(small_max(a, axis), a.max(axis))
    np.testing.assert_array_equal(small_min(a, axis), a.min(axis))


def test_small_sum_of_an_empty_axis_is_zero() -> None:
    out = small_sum(np.zeros((0, 3)))
    assert out.shape == (3,) and not np.any(out)


def test_small_norm_matches_linalg_norm_under_vmap() -> None:
    v = np.random.default_rng(1).normal(size=(50, 3))
    np.testing.assert_allclose(jax.vmap(small_norm)(v), np.linalg.norm(v, axis=1), rtol=1e-15)


def test_small_max_gradient_picks_the_largest_entry() -> None:
    a = jnp.asarray([0.3, 2.0, -1.0, 1.5])
    np.testing.assert_array_equal(jax.grad(small_max)(a), [0.0, 1.0, 0.0, 0.0])


@pytest.mark.parametrize("test", [all_finite, all_finite_once, jax.jit(all_finite_once)])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_all_finite_catches_each_non_finite_entry(bad: float, test) -> None:
    tree = {"a": np.ones((3, 3)), "b": np.zeros(4), "k": np.arange(3)}
    assert bool(test(tree))
    for name, shape in (("a", (3, 3)), ("b", (4,))):
        for i in range(int(np.prod(shape))):
            t = {k: np.array(v, dtype=v.dtype) for k, v in tree.items()}
            t[name].reshape(-1)[i] = bad
            assert not bool(test(t)), (name, i)


@pytest.mark.parametrize("test", [all_finite, all_finite_once])
def test_all_finite_is_not_fooled_by_huge_finite_values(test) -> None:
    assert bool(test(np.full(9, 1e308)))
    assert bool(test(np.arange(3)))  # no float leaf: nothing to test


def test_once_passes_a_flag_through_unchanged_under_vmap() -> None:
    flags = np.array([True, False, True, False])
    np.testing.assert_array_equal(jax.jit(jax.vmap(once))(flags), flags)
    assert bool(once(True)) and not bool(once(np.False_))
