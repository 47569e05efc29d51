"""The tuning problem: sampled batches, the differentiable loss of theta, and its gradient.

Data flow (one way): theta -> design (poles, eps per channel, mu, Q_x, Q_z;
:class:`tuning.params.PoleMap`) -> ``fasjax.design_gains`` (Lemma 2, P, compensator) ->
``fasjax.make_shared`` -> ``fasjax.rollout`` (sample-and-hold control, RK4) -> metrics ->
:class:`tuning.losses.Loss` and the input-bound constraint.

The objective is ``f(theta) + C(theta; lambda)``: ``f`` the weighted loss terms (mean over the
batch) and ``C`` the augmented-Lagrangian term of the constraints ``g_i <= 0`` (one per
trajectory: its smooth input peak, an upper bound of the peak, below the bound), with the
multipliers ``lambda`` an input (all zeros: the quadratic penalty).

Gradient modes:
    "forward": ``jax.jacfwd`` over theta (one tangent per parameter, no extra memory);
    "forward_K": ``jax.jacfwd`` over the 6 effective feedback gains K (= A + (rho^2/4eps) P_L^T),
        chained with the Jacobian dK/dtheta of the gain design. Exact for every loss term and
        the constraint, since none reads the Lyapunov certificate (P, eps, mu and Q enter the
        closed loop only through K); it costs the same whatever the number of parameters;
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
from fasjax._reference import state_on_reference
from fasjax._rollout import CPU_COMPILER_OPTIONS
from fasjax.errors import ConfigError, SpecError

from . import losses
from .params import PoleMap
from .spec import Spec

#: a state entry beyond this (m, m/s, rad/s) fails a training trajectory: a loop that
#: diverges is stopped while its errors are still of a size the loss can weigh
DIVERGENCE_LIMIT = 100.0


def base_config(spec: Spec) -> fj.Config:
    """The fixed part of the closed loop (nominal model, reference, design choices, control
    period), with the spec's starting gains. Raises the core's error if the starting
    eigenvalues break Condition 1 or eps <= 0."""
    d, p, s = spec.design, spec.params, spec.simulation
    return fj.paper_setup(
        x_poles=p.x_poles, z_poles=p.z_poles, epsilon=p.start_epsilon, mu=d.mu,
        rho=d.rho, robust=d.robust, p_method=d.p_method, control_period=s.control_period,
        saturate=s.saturate, divergence_limit=DIVERGENCE_LIMIT)


def pole_map(spec: Spec) -> tuple[PoleMap, np.ndarray]:
    """The parametrisation of the spec and the starting theta (validated)."""
    return PoleMap.from_params(spec.params, spec.design.mu)


def sample_batch(spec: Spec, seed: int, n: int) -> tuple[np.ndarray, Any, Any]:
    """``(x0s (n, 6), disturbances, plants)`` drawn with ``seed`` from the spec's
    distributions by the samplers of :mod:`fasjax.families`; the first ``on_reference``
    fraction of the batch starts exactly on the reference."""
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
    n_on = int(round(sc.on_reference * n))
    if n_on:
        x0s = np.array(x0s)
        x0s[:n_on] = state_on_reference(fj.PaperReference(), base_config(spec).gravity)
    return x0s, dist, plants


def initial_errors(x0s: np.ndarray) -> np.ndarray:
    """(B,) squared initial tracking errors (x - x*)^2 + (z - z*)^2 at t = 0 (m^2)."""
    x0s = np.asarray(x0s, float)
    return (x0s[:, 0] - math.sin(0.0)) ** 2 + (x0s[:, 1] - math.cos(0.0)) ** 2


def make_loss(spec: Spec) -> losses.Loss:
    """The spec's loss (unknown term names raise SpecError with the nearest name)."""
    return losses.from_weights(spec.loss.weights, spec.loss.reduce, spec.loss.temperature)


@dataclasses.dataclass
class Problem:
    """The objective over one batch as a function of theta, with its gradient.

    Attributes:
        spec: the tuning spec. cfg: the fixed closed-loop setup. pmap: the parametrisation.
        theta0: the starting parameters. loss: the loss. scen: the batch (a Scenario).
        batch: its size. e0: (B,) squared initial errors. mode: the gradient mode.
        multipliers: (B,) the augmented Lagrangian's multipliers (zeros: the quadratic
            penalty).
        last_excess: the constraint values g (B,) of the last gradient call.

    The compiled objective and gradients are kept in a table that copies made with
    ``dataclasses.replace`` share; an entry is reused only by a problem whose loss reads
    the same setup, design map, loss, initial errors and loss-relevant settings (see
    :meth:`_compile_key`), so that a copy with another horizon or constraint compiles its
    own.
    """

    spec: Spec
    cfg: fj.Config
    pmap: PoleMap
    theta0: np.ndarray
    loss: losses.Loss
    scen: Any
    batch: int
    e0: np.ndarray
    mode: str = "forward_K"
    multipliers: np.ndarray | None = None
    last_excess: np.ndarray | None = None
    _compiled: dict[tuple, Callable] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.multipliers is None:
            self.multipliers = np.zeros(self.batch)

    @property
    def dtype(self) -> Any:
        return np.dtype(self.spec.simulation.precision)

    @property
    def constrained(self) -> bool:
        return self.spec.constraint.input_bound != "none"

    def options(self) -> fj.Options:
        s = self.spec.simulation
        n = fj.steps_for(s.t_final, s.dt)
        every = fj.steps_for(s.control_period, s.dt, name="control_period")
        tail = -1 if s.t_settle is None else fj.steps_for(s.t_settle, s.dt, name="t_settle")
        return fj.Options(n_steps=n, control_every=every, saturate=s.saturate,
                          diagnostics="basic", block=s.block, tail_start=tail,
                          smooth_p=self.spec.constraint.smooth_p)

    def context(self, e0: Any = None) -> losses.Context:
        opts = self.options()
        return losses.Context(
            u_max=tuple(self.cfg.u_max), hover_thrust=0.5 * self.cfg.mass * self.cfg.gravity,
            error_scale=self.spec.loss.error_scale,
            initial_error_sq=self.e0 if e0 is None else e0,
            peak_factor=float((opts.n_steps + 1) ** (1.0 / opts.smooth_p)))

    # ---- pieces ----------------------------------------------------------------------
    def gains(self, theta: Array) -> Any:
        """Traced design: theta -> FASGains (float64 when x64 is on)."""
        d = self.pmap.design(theta)
        s = self.spec.design
        return fj.design_gains(d.x_poles, d.z_poles, mu=d.mu, epsilon=d.epsilon,
                               rho=jnp.asarray(s.rho), robust=s.robust, p_method=s.p_method,
                               Q_x=d.Q_x, Q_z=d.Q_z)

    def feedback_gains(self, theta: Array) -> Array:
        """The 6 effective feedback gains (K_x, K_z) at theta (traceable)."""
        g = self.gains(theta)
        return jnp.concatenate([g.x.K, g.z.K])

    def objective(self, metrics: dict, lam: Array, ctx: losses.Context
                  ) -> tuple[Array, dict, Array]:
        """``(value, parts, g)`` from a rollout's metrics: the loss, plus the constraint's
        augmented-Lagrangian term with multipliers ``lam``; the parts (batch means) include
        ``objective`` (the loss terms alone), ``penalty`` (the quadratic penalty, lambda = 0)
        and ``violation`` (the largest relative excess of an input peak over its bound)."""
        value, parts = self.loss(metrics, ctx)
        parts = dict(parts, objective=value)
        g = losses.input_bound_excess(metrics, ctx)
        if self.constrained:
            rho = self.spec.constraint.rho
            term = losses.augmented_lagrangian(g, lam, rho)
            parts["penalty"] = losses.augmented_lagrangian(g, jnp.zeros_like(g), rho)
            parts["constraint"] = term
            value = value + term
        exact = jnp.maximum(metrics["peak_u1"] / ctx.u_max[0], metrics["peak_u2"] / ctx.u_max[1])
        parts["violation"] = jnp.max(jnp.maximum(exact - 1.0, jnp.zeros_like(exact)))
        return value, parts, g

    def _loss_of_gains(self, gains: Any, scen: Any, lam: Array) -> tuple[Array, tuple]:
        shared = fj.make_shared(self.cfg, self.spec.simulation.dt, gains=gains,
                                dtype=self.dtype)
        metrics, _ = fj.rollout(shared, scen, self.options())
        value, parts, g = self.objective(metrics, lam, self.context())
        return value, (parts, g)

    def _loss_of_theta(self, theta: Array, scen: Any, lam: Array) -> tuple:
        return self._loss_of_gains(self.gains(theta), scen, lam)

    # ---- public ----------------------------------------------------------------------
    def _lam(self, multipliers: Any) -> Array:
        m = self.multipliers if multipliers is None else multipliers
        return jnp.asarray(np.asarray(m, np.float64), jnp.float64)

    def _compile_key(self, kind: str) -> tuple:
        """What a compiled function of ``kind`` reads from the problem besides its arguments
        (theta, the batch, the multipliers): the objects it closes over, by identity (the
        function keeps them alive), and the settings of the rollout, the design and the
        constraint term."""
        s, c = self.spec, self.spec.constraint
        return (kind, id(self.cfg), id(self.pmap), id(self.loss), id(self.e0),
                repr(s.simulation), repr(s.design), repr(s.loss), c.input_bound, c.rho,
                c.smooth_p)

    def _jit(self, kind: str, make: Callable[[], Callable]) -> Callable:
        """The compiled function of ``kind`` for this problem (built by ``make`` once), with
        the rollout's CPU options (512-bit vectors, fast math with NaNs honoured) for the
        whole program."""
        key = self._compile_key(kind)
        if key not in self._compiled:
            self._compiled[key] = jax.jit(make(), compiler_options=CPU_COMPILER_OPTIONS)
        return self._compiled[key]

    def value(self, theta: Any, multipliers: Any = None) -> tuple[float, dict[str, float]]:
        """The objective at theta (forward rollout only) and its parts; ``multipliers``
        default to the problem's."""
        with jax.enable_x64(True):
            fn = self._jit("value", lambda: lambda th, sc, lam: self._loss_of_theta(th, sc, lam))
            v, (parts, _) = fn(jnp.asarray(theta, jnp.float64), self.scen, self._lam(multipliers))
        return float(v), {k: float(a) for k, a in parts.items()}

    def value_and_grad(self, theta: Any,
                       mode: str | None = None) -> tuple[float, np.ndarray, dict[str, float]]:
        """The objective, its gradient with respect to theta (numpy float64) and its parts
        (the constraint values g land in :attr:`last_excess`); ``mode`` overrides the
        problem's gradient mode."""
        mode = self.mode if mode is None else mode
        with jax.enable_x64(True):
            fn = self._jit(f"grad:{mode}", lambda: self._grad_fn(mode))
            v, g, (parts, excess) = fn(jnp.asarray(theta, jnp.float64), self.scen,
                                       self._lam(None))
        self.last_excess = np.asarray(excess, np.float64)
        return float(v), np.asarray(g, dtype=np.float64), {k: float(a) for k, a in
                                                           parts.items()}

    def _grad_fn(self, mode: str) -> Callable:
        if mode == "forward":
            def fwd(theta: Array, scen: Any, lam: Array) -> tuple:
                def f(th: Array) -> tuple:
                    v, aux = self._loss_of_theta(th, scen, lam)
                    return v, (v, aux)
                g, (v, aux) = jax.jacfwd(f, has_aux=True)(theta)
                return v, g, aux
            return fwd
        if mode == "reverse":
            def rev(theta: Array, scen: Any, lam: Array) -> tuple:
                (v, aux), g = jax.value_and_grad(
                    lambda th: self._loss_of_theta(th, scen, lam), has_aux=True)(theta)
                return v, g, aux
            return rev
        if mode == "forward_K":
            def fwd_k(theta: Array, scen: Any, lam: Array) -> tuple:
                g0 = jax.lax.stop_gradient(self.gains(theta))
                K0 = jnp.concatenate([g0.x.K, g0.z.K])

                def f(K: Array) -> tuple:
                    gk = dataclasses.replace(
                        g0, x=dataclasses.replace(g0.x, K=K[:4]),
                        z=dataclasses.replace(g0.z, K=K[4:]))
                    v, aux = self._loss_of_gains(gk, scen, lam)
                    return v, (v, aux)

                dl_dK, (v, aux) = jax.jacfwd(f, has_aux=True)(K0)
                dK = jax.jacfwd(self.feedback_gains)(theta)
                return v, dl_dK @ dK, aux
            return fwd_k
        raise SpecError(f"gradient mode must be one of forward, forward_K, reverse; got "
                        f"{mode!r}")

    def check(self, theta: Any) -> fj.Config:
        """The core's validation of the design at theta (Condition 1, distinct eigenvalues,
        det V != 0, eps > 0, Q positive definite): the Config, or a ConfigError."""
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
                   batch=batch, e0=initial_errors(x0s),
                   mode=spec.gradient.mode if mode is None else mode)
    prob.options()  # validates t_final, dt, t_settle and control_period as multiples
    return prob
