"""The tuning problem: sampled batches, the differentiable loss of theta, and its gradient.

Data flow (one way): theta -> (poles, eps, mu) (:class:`tuning.params.PoleMap`) ->
``fasjax.design_gains`` (Lemma 2, P, compensator) -> ``fasjax.make_shared`` ->
``fasjax.rollout`` (sample-and-hold control, RK4) -> metrics -> :class:`tuning.losses.Loss`.

Gradient modes:
    "forward": ``jax.jacfwd`` over theta (one tangent per parameter, no extra memory);
    "forward_K": ``jax.jacfwd`` over the 6 effective feedback gains K (= A + (rho^2/4eps) P_L^T),
        chained with the Jacobian dK/dtheta of the gain design. Exact for every loss term here,
        since none reads the Lyapunov certificate (P enters the closed loop only through K);
    "reverse": ``jax.value_and_grad`` with ``jax.checkpoint`` around each chunk of steps.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

import fasjax as fj
from fasjax import families
from fasjax._rollout import CPU_COMPILER_OPTIONS
from fasjax.errors import ConfigError, SpecError

from . import losses
from .params import PoleMap
from .spec import Spec


def base_config(spec: Spec) -> fj.Config:
    """The fixed part of the closed loop (nominal model, reference, design choices, control
    period), with the spec's starting gains. Raises the core's ValueError if the starting
    eigenvalues break Condition 1 or eps <= 0."""
    d, p, s = spec.design, spec.params, spec.simulation
    return fj.paper_setup(
        x_poles=p.x_poles, z_poles=p.z_poles, epsilon=p.epsilon, mu=d.mu, rho=d.rho,
        robust=d.robust, p_method=d.p_method, control_period=s.control_period,
        saturate=s.saturate)


def pole_map(spec: Spec) -> tuple[PoleMap, np.ndarray]:
    """The parametrisation of the spec and the starting theta (validated)."""
    p = spec.params
    return PoleMap.from_start(
        p.x_poles, p.z_poles, p.epsilon, spec.design.mu, x_form=p.x_form, z_form=p.z_form,
        gap_map=p.gap_map, margin=p.margin, min_gap=p.min_gap, tune_epsilon=p.tune_epsilon,
        tune_mu=p.tune_mu)


def sample_batch(spec: Spec, seed: int, n: int) -> tuple[np.ndarray, Any, Any]:
    """``(x0s (n, 6), disturbances, plants)`` drawn with ``seed`` from the spec's
    distributions by the samplers of :mod:`fasjax.families`."""
    sc = spec.scenarios
    with jax.enable_x64(True):  # the same draws whatever the caller's precision
        k = jax.random.split(jax.random.PRNGKey(seed), 5)
        x0s = families.perturb_states(k[0], n, sc.x0_base, sc.x0_scale)
        dist = fj.SumOf((
            families.sample_sinusoids(k[1], n, amplitude=sc.sinusoid_amplitude,
                                      frequency=sc.sinusoid_frequency),
            families.sample_gusts(k[2], n, onset=(0.0, spec.simulation.t_final),
                                  duration=sc.gust_duration, size=sc.gust_size),
            families.sample_biases(k[3], n, size=sc.bias_size)))
        plants = families.sample_plants(k[4], n, mass=sc.mass, inertia=sc.inertia)
    return x0s, dist, plants


def make_loss(spec: Spec) -> losses.Loss:
    """The spec's loss (unknown term names raise ValueError with the nearest name)."""
    return losses.from_weights(spec.loss.weights, spec.loss.reduce, spec.loss.temperature)


@dataclasses.dataclass
class Problem:
    """The loss over one batch as a function of theta, with its gradient.

    Attributes:
        spec: the tuning spec. cfg: the fixed closed-loop setup. pmap: the parametrisation.
        theta0: the starting parameters. loss: the loss. scen: the batch (a Scenario).
        batch: its size.
    """

    spec: Spec
    cfg: fj.Config
    pmap: PoleMap
    theta0: np.ndarray
    loss: losses.Loss
    scen: Any
    batch: int
    mode: str = "forward_K"
    _value: Callable | None = None
    _grad: dict[str, Callable] = dataclasses.field(default_factory=dict)

    @property
    def dtype(self) -> Any:
        return np.dtype(self.spec.simulation.precision)

    def options(self) -> fj.Options:
        s = self.spec.simulation
        n = fj.steps_for(s.t_final, s.dt)
        every = fj.steps_for(s.control_period, s.dt, name="control_period")
        return fj.Options(n_steps=n, control_every=every, saturate=s.saturate,
                          diagnostics="basic", block=s.block)

    def context(self) -> losses.Context:
        return losses.Context(u_max=tuple(self.cfg.u_max),
                              hover_thrust=0.5 * self.cfg.mass * self.cfg.gravity)

    # ---- pieces ----------------------------------------------------------------------
    def gains(self, theta: Array) -> Any:
        """Traced design: theta -> FASGains (float64 when x64 is on)."""
        xp, zp, eps, mu = self.pmap.unpack(theta)
        d = self.spec.design
        return fj.design_gains(xp, zp, mu=mu, epsilon=eps, rho=jnp.asarray(d.rho),
                               robust=d.robust, p_method=d.p_method)

    def feedback_gains(self, theta: Array) -> Array:
        """The 6 effective feedback gains (K_x, K_z) at theta (traceable)."""
        g = self.gains(theta)
        return jnp.concatenate([g.x.K, g.z.K])

    def _loss_of_gains(self, gains: Any, scen: Any) -> tuple[Array, dict]:
        shared = fj.make_shared(self.cfg, self.spec.simulation.dt, gains=gains,
                                dtype=self.dtype)
        metrics, _ = fj.rollout(shared, scen, self.options())
        value, parts = self.loss(metrics, self.context())
        return value, parts

    def _loss_of_theta(self, theta: Array, scen: Any) -> tuple:
        return self._loss_of_gains(self.gains(theta), scen)

    # ---- public ----------------------------------------------------------------------
    def value(self, theta: Any) -> tuple[float, dict[str, float]]:
        """The loss at theta (forward rollout only) and its parts."""
        with jax.enable_x64(True):
            if self._value is None:
                self._value = jax.jit(lambda th, sc: self._loss_of_theta(th, sc),
                                      compiler_options=CPU_COMPILER_OPTIONS)
            v, parts = self._value(jnp.asarray(theta, jnp.float64), self.scen)
        return float(v), {k: float(a) for k, a in parts.items()}

    def value_and_grad(self, theta: Any,
                       mode: str | None = None) -> tuple[float, np.ndarray, dict[str, float]]:
        """The loss, its gradient with respect to theta (numpy float64) and its parts;
        ``mode`` overrides the problem's gradient mode."""
        mode = self.mode if mode is None else mode
        with jax.enable_x64(True):
            if mode not in self._grad:
                # the rollout's CPU options (512-bit vectors, fast math with NaNs honoured)
                # apply to the whole differentiated program
                self._grad[mode] = jax.jit(self._grad_fn(mode),
                                           compiler_options=CPU_COMPILER_OPTIONS)
            v, g, parts = self._grad[mode](jnp.asarray(theta, jnp.float64), self.scen)
        return float(v), np.asarray(g, dtype=np.float64), {k: float(a) for k, a in
                                                           parts.items()}

    def _grad_fn(self, mode: str) -> Callable:
        if mode == "forward":
            def fwd(theta: Array, scen: Any) -> tuple:
                def f(th: Array) -> tuple:
                    v, parts = self._loss_of_theta(th, scen)
                    return v, (v, parts)
                g, (v, parts) = jax.jacfwd(f, has_aux=True)(theta)
                return v, g, parts
            return fwd
        if mode == "reverse":
            def rev(theta: Array, scen: Any) -> tuple:
                (v, parts), g = jax.value_and_grad(
                    lambda th: self._loss_of_theta(th, scen), has_aux=True)(theta)
                return v, g, parts
            return rev
        if mode == "forward_K":
            def fwd_k(theta: Array, scen: Any) -> tuple:
                g0 = jax.lax.stop_gradient(self.gains(theta))
                K0 = jnp.concatenate([g0.x.K, g0.z.K])

                def f(K: Array) -> tuple:
                    gk = dataclasses.replace(
                        g0, x=dataclasses.replace(g0.x, K=K[:4]),
                        z=dataclasses.replace(g0.z, K=K[4:]))
                    v, parts = self._loss_of_gains(gk, scen)
                    return v, (v, parts)

                dl_dK, (v, parts) = jax.jacfwd(f, has_aux=True)(K0)
                dK = jax.jacfwd(self.feedback_gains)(theta)
                return v, dl_dK @ dK, parts
            return fwd_k
        raise SpecError(f"gradient mode must be one of forward, forward_K, reverse; got "
                         f"{mode!r}")

    def check(self, theta: Any) -> fj.Config:
        """The core's validation of the gains at theta (Condition 1, distinct eigenvalues,
        det V != 0, eps > 0): the Config, or ValueError."""
        values = self.pmap.values(theta)
        if not all(math.isfinite(abs(v)) for v in values["x_poles"] + values["z_poles"]):
            raise ConfigError(f"non-finite eigenvalues {values}")
        return self.cfg.replace(**values)


def build_problem(spec: Spec, *, seed: int | None = None, batch: int | None = None,
                  mode: str | None = None) -> Problem:
    """The training problem of ``spec`` (or, with ``seed``/``batch``, the same loss on
    another batch). Every input error is raised here, before anything compiles."""
    cfg = base_config(spec)
    pmap, theta0 = pole_map(spec)
    loss = make_loss(spec)
    seed = spec.train.seed if seed is None else seed
    batch = spec.train.batch if batch is None else batch
    with jax.enable_x64(True):
        x0s, dist, plants = sample_batch(spec, seed, batch)
        scen = fj.make_scenarios(cfg, x0s, dist, plants=plants,
                                 dtype=np.dtype(spec.simulation.precision))
    prob = Problem(spec=spec, cfg=cfg, pmap=pmap, theta0=theta0, loss=loss, scen=scen,
                   batch=batch, mode=spec.gradient.mode if mode is None else mode)
    prob.options()  # validates t_final, dt and control_period as multiples
    return prob
