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


def test_sincos_derivatives_to_fourth_order_match_numpy_in_both_modes():
    """The derivative rule (d sin = cos dx, d cos = -sin dx) holds at every order, forward and
    reverse, as the Lyapunov diagnostics (nested jvp) and the references' autodiff need."""
    import jax

    from fasjax._math import cos, sin

    x = jnp.linspace(-40.0, 40.0, 2001)
    xs = np.asarray(x)
    def forward_derivative(h):
        return lambda v: jax.jvp(h, (v,), (1.0,))[1]

    # the k-th derivative of sin is sin(x + k pi/2), of cos cos(x + k pi/2); odd orders by
    # reverse mode, even ones by forward mode, each on top of the last
    for f, ref in ((sin, np.sin), (cos, np.cos)):
        g = f
        for k in range(1, 5):
            g = jax.grad(g) if k % 2 else forward_derivative(g)
            got = jax.vmap(g)(x)
            np.testing.assert_allclose(got, ref(xs + k * np.pi / 2), atol=2e-14, err_msg=f"{k}")


def test_sincos_jvp_matches_central_differences_in_float32():
    import jax

    x = jnp.asarray(np.random.default_rng(1).uniform(-5, 5, 64), jnp.float32)
    h = 1e-2
    for i in range(2):
        tangent = jax.jvp(lambda v, i=i: sincos(v)[i], (x,), (jnp.ones_like(x),))[1]
        assert tangent.dtype == jnp.float32
        fd = (np.asarray(sincos(x.astype(jnp.float64) + h)[i])
              - np.asarray(sincos(x.astype(jnp.float64) - h)[i])) / (2 * h)
        np.testing.assert_allclose(tangent, fd, atol=2e-5)  # h^2/6 truncation ~ 2e-5
