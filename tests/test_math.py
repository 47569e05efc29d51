"""The rollout's sine and cosine against NumPy's."""

import jax.numpy as jnp
import numpy as np
import pytest

from fasjax._math import sincos


@pytest.mark.parametrize("dtype,tol", [(np.float64, 4e-16), (np.float32, 1.5e-7)])
@pytest.mark.parametrize("limit", [1.6, 60.0, 2000.0])
def test_sincos_matches_numpy_to_a_few_ulp(dtype, tol, limit):
    x = np.random.default_rng(0).uniform(-limit, limit, 100_000).astype(dtype)
    s, c = sincos(jnp.asarray(x))
    assert s.dtype == dtype and c.dtype == dtype
    xs = x.astype(np.float64)
    # a few ulp of the result, plus the rounding of x itself (|x| eps) for large arguments
    bound = tol + limit * np.finfo(dtype).eps
    assert np.max(np.abs(np.asarray(s, np.float64) - np.sin(xs))) <= bound
    assert np.max(np.abs(np.asarray(c, np.float64) - np.cos(xs))) <= bound


def test_sincos_is_exact_at_multiples_of_half_pi_and_differentiates_to_cos():
    import jax

    s, c = sincos(jnp.asarray([0.0, np.pi / 2, np.pi, -np.pi / 2]))
    np.testing.assert_allclose(s, [0, 1, 0, -1], atol=1e-15)
    np.testing.assert_allclose(c, [1, 0, -1, 0], atol=1e-15)
    x = jnp.linspace(-3.0, 3.0, 101)
    ds = jax.vmap(jax.grad(lambda v: sincos(v)[0]))(x)
    np.testing.assert_allclose(ds, np.cos(np.asarray(x)), atol=1e-14)
