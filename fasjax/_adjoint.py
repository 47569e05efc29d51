"""Structured reverse mode of a continuous-control RK4 rollout (``Options(adjoint="stages")``).

JAX's reverse mode through a checkpointed chunk of steps stores the residuals of every
operation of every step, and XLA's CPU compiler fuses the transposed step into a few hundred
kernels, most of them recomputing parts of the forward step. This module writes the backward
pass of a chunk by hand instead, as the discrete adjoint of RK4, and leaves to ``jax.vjp`` only
the two pieces inside a step, each evaluated where its inputs are stored:

1. the chunk is recomputed, storing per step the carry (the parts the loss depends on);
2. in reverse step order: RK4's stage points 2-4 and its result are recomputed from the step's
   start (their fields are the primal parts of step 4's vjps, so XLA computes them once), and
   the cotangent goes through the step's bookkeeping (record, metrics, failure test and
   freeze; the stored next carry says which trajectories survived, so the test is not
   re-derived) by ``jax.vjp``;
3. then through RK4, stage 4 to stage 1, written out:
   ``lambda_k_i = h (b_i lambda_new + a_i g_(i+1))`` and ``g_i = J_i^T lambda_k_i`` by
   ``jax.vjp`` of the closed-loop vector field at stage i's point, where b = (1/6, 1/3, 1/3,
   1/6) are RK4's weights and a = (1/2, 1/2, 1) the coefficients of k_i in stage i+1's point;
   each g_i is computed once (``_computed_once``; its ``StepParts.short_rows`` excepted),
   which keeps XLA from fusing the stages' backward passes into each other; the state's
   cotangent is then
   ``lambda_s + lambda_new + sum_i g_i``. The controller's ``reverse_step`` is what these vjps
   differentiate (the FAS law's is written by hand, :func:`fasjax.fas_inputs`).

Cotangents flow to every perturbed leaf of the shared parameters, the scenarios and the
reference table (``custom_vjp`` with symbolic zeros: unperturbed leaves cost nothing), and to
the step h through RK4's weights (``sum_i <h (b_i lambda_new + a_i g_(i+1)), k_i> / h``) as
well as through time. A perturbed scalar shared by the batch (a gain, when the controller
splits its gain vectors into scalars) enters the stages' vjps as a row of per-trajectory
copies, broadcast inside each backward step (a splat in each fused loop, not an array read
from memory): its cotangent accumulates per trajectory and is summed over the batch once per
rollout, not by a reduction kernel in every stage.
A ``custom_vjp`` has no forward mode: ``jax.jvp``/``jax.jacfwd`` of a rollout with this option
raise JAX's error; use the default ``adjoint="checkpoint"`` there.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from jax import Array
from jax.custom_derivatives import SymbolicZero
from jax.extend.core import Literal

from ._math import _computed_once

#: RK4: stage i's weight b_i in the update, and the coefficient a_i of k_i in stage i+1's point
RK4_WEIGHT = (1.0 / 6.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 6.0)
RK4_NEXT = (0.5, 0.5, 1.0, 0.0)


def rk4_update(x: Any, slopes: Any, h: Array) -> Any:
    """RK4's result ``x + h (k1 + 2 k2 + 2 k3 + k4) / 6`` for the four stage slopes
    ``slopes`` (each a pytree like ``x``, leaf shapes alike); ``h`` the scalar step (s)."""
    return jax.tree_util.tree_map(
        lambda xi, d1, d2, d3, d4: xi + (h / 6.0) * (d1 + 2.0 * (d2 + d3) + d4), x, *slopes)


class StepParts(NamedTuple):
    """The pieces of one batched step that the adjoint differentiates (batch last).

    ``parts(args, state, k) -> state_next``: the forward step.
    ``glue(args, state, inst, new, alive_next, k) -> state_next``: record, metrics, failure
    freeze given the test's outcome. ``stage(args, point, i, k) -> (sdot, cdot, u_raw,
    u_app)``: the closed loop of *one* trajectory (``args`` with that trajectory's scenario,
    ``point`` without the batch axis) at stage i (0-3) of step k; the adjoint vmaps
    it (at the three later stages also to recompute RK4's points). ``instant(args, state,
    k)``: stage 1, the closed loop at the step's start, with fields sdot, cdot, u_raw, u_app
    and valid (recomputed in the backward step: no dearer than storing it). ``args`` is the
    pytree ``(shared, scenarios, reference_table)``; ``state`` is ``(carry, accumulators)``
    with the RK4 state at ``carry.s`` and ``carry.c``. ``short_rows``: the rows of ``carry.s``
    (when it travels as rows) whose stage-point cotangent is a short sum, which XLA recomputes
    in each consumer more cheaply than it stores it; every other cotangent is kept computed
    once.
    """

    parts: Callable[..., tuple]
    glue: Callable[..., Any]
    stage: Callable[..., tuple]
    instant: Callable[..., Any]
    short_rows: tuple[int, ...] = ()


def _is_float(x: Any) -> bool:
    return jnp.issubdtype(jnp.result_type(x), jnp.inexact)


def _split(tree: Any, mask: Callable[[Any], bool] = _is_float
           ) -> tuple[list, Callable[[list], Any]]:
    """The leaves of ``tree`` selected by ``mask``, and a function that puts new values for
    them back into the tree (the other leaves unchanged)."""
    leaves, treedef = jax.tree_util.tree_flatten(tree)
    pick = [mask(leaf) for leaf in leaves]

    def rebuild(values: list) -> Any:
        it = iter(values)
        return treedef.unflatten([next(it) if p else leaf
                                  for leaf, p in zip(leaves, pick, strict=True)])

    return [leaf for leaf, p in zip(leaves, pick, strict=True) if p], rebuild


def _add(a: Any, b: Any) -> Any:
    return jax.tree_util.tree_map(jnp.add, a, b)


def _scale(a: Any, x: Any) -> Any:
    return jax.tree_util.tree_map(lambda v: a * v, x)


def _dot_rows(a: Any, b: Any) -> Array:
    """Per trajectory (the last axis), the sum over everything else of the elementwise
    product of two matching pytrees."""
    terms = [jnp.sum(x * y, axis=tuple(range(jnp.ndim(x) - 1)))
             for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b),
                             strict=True)]
    return sum(terms[1:], terms[0])


def _dependence(fn: Callable[[list], list], example: list) -> list[set[int]]:
    """For each output leaf of ``fn`` (a list of arrays -> a list of arrays), the indices of
    the input leaves it may depend on: a conservative data-flow pass over its jaxpr (each
    equation's outputs depend on all of its inputs)."""
    closed = jax.make_jaxpr(fn)(example)
    deps: dict = {v: {i} for i, v in enumerate(closed.jaxpr.invars)}
    for eqn in closed.jaxpr.eqns:
        d: set[int] = set()
        for v in eqn.invars:
            if not isinstance(v, Literal):
                d |= deps.get(v, set())
        for v in eqn.outvars:
            deps[v] = d
    return [set() if isinstance(v, Literal) else deps.get(v, set())
            for v in closed.jaxpr.outvars]


def stages_scan(args: Any, axes: Any, step: StepParts, dt_leaf: int, run: Callable[..., Any]
                ) -> Callable[[Any, Array], Any]:
    """``rollout(state, steps) -> state``: the chunks ``steps`` (n_chunks, L) run one after
    the other (``run(args, state, ks)`` per chunk), with the structured adjoint above as its
    reverse mode. ``axes``: ``args``' pytree with -1 on the leaves that carry the batch (last
    axis) and None on those shared by it. ``dt_leaf``: the position of the step h among the
    leaves of ``args``."""
    arg_leaves, arg_def = jax.tree_util.tree_flatten(args)
    n_args = len(arg_leaves)
    arg_axes = arg_def.flatten_up_to(axes)
    batch = next(leaf.shape[-1] for leaf, a in zip(arg_leaves, arg_axes, strict=True)
                 if a is not None)

    def forward(values: list, state: Any, steps: Array) -> tuple[Any, Any]:
        a = arg_def.unflatten(values)
        return jax.lax.scan(lambda st, ks: (run(a, st, ks), st), state, steps)

    @jax.custom_vjp
    def rollout(leaves: list, state: Any, steps: Array) -> Any:
        return forward(leaves, state, steps)[0]

    def fwd(leaves: list, state: Any, steps: Any) -> tuple[Any, tuple]:
        values = [leaf.value for leaf in leaves]
        flags = tuple(jnp.zeros((0,)) if leaf.perturbed and _is_float(leaf.value) else None
                      for leaf in leaves)
        state = jax.custom_derivatives.custom_vjp_primal_tree_values(state)
        steps = steps.value
        final, starts = forward(values, state, steps)
        return final, (values, state, starts, steps, flags)

    def bwd(res: tuple, ct: Any) -> tuple:
        values, state, starts, steps, flags = res
        var_idx = [i for i, f in enumerate(flags) if f is not None]
        args0 = arg_def.unflatten(values)

        def with_vars(vs: list) -> Any:
            leaves = list(values)
            for i, v in zip(var_idx, vs, strict=True):
                leaves[i] = v
            return arg_def.unflatten(leaves)

        vs0 = [values[i] for i in var_idx]
        h_pos = var_idx.index(dt_leaf) if dt_leaf in var_idx else None
        # in the stages' backward passes a perturbed scalar shared by the batch enters as a
        # row of per-trajectory copies, so that its cotangent accumulates per trajectory and
        # is summed over the batch once at the end, not in every stage (a reduction each)
        var_axes = [arg_axes[q] for q in var_idx]
        as_row = [a is None and jnp.ndim(v) == 0 for v, a in zip(vs0, var_axes, strict=True)]
        stage_axes = [-1 if (r or a is not None) else None
                      for r, a in zip(as_row, var_axes, strict=True)]

        def stage_vars() -> list:
            """The shared variables as the stages' vjps take them: a row-wise scalar as its
            broadcast. Called inside the backward step, so that XLA broadcasts the scalar in
            each fused loop that reads it; built once outside, the rows would be
            loop-carried arrays that dozens of loops of each step read from memory."""
            return [jnp.broadcast_to(v, (batch,)) if r else v
                    for v, r in zip(vs0, as_row, strict=True)]

        var_set = set(var_idx)
        const_idx = [q for q, a in enumerate(arg_axes) if a is not None and q not in var_set]
        consts = [values[q] for q in const_idx]
        h = values[dt_leaf]
        weights = jnp.asarray(RK4_WEIGHT, h.dtype)
        nexts = jnp.asarray(RK4_NEXT, h.dtype)

        # which float leaves of the state carry a cotangent: those the loss reads at the end
        # (the others arrive as symbolic zeros), closed under a step's data flow backwards
        state_f, rebuild_state = _split(state)
        state_leaves = jax.tree_util.tree_leaves(state)
        ct_leaves = jax.tree_util.tree_leaves(ct, is_leaf=lambda x: isinstance(x, SymbolicZero))
        ct_f = [c for c, leaf in zip(ct_leaves, state_leaves, strict=True) if _is_float(leaf)]
        live = {j for j, c in enumerate(ct_f) if not isinstance(c, SymbolicZero)}

        def step_f(sf: list) -> list:
            return _split(step.parts(args0, rebuild_state(sf), steps[0, 0]))[0]

        deps = _dependence(step_f, state_f)
        while True:
            grown = live | {i for j in live for i in deps[j]}
            if grown == live:
                break
            live = grown
        live_idx = sorted(live)
        # a leaf made live by the closure (a later step reads it) may have no cotangent of
        # its own at the end: it starts from zero
        lam0 = [jnp.zeros_like(state_f[j]) if isinstance(ct_f[j], SymbolicZero) else ct_f[j]
                for j in live_idx]
        # the recomputation stores the leaves the backward step reads: the flags and the
        # live floats; a float no live output depends on enters the step's backward as 0
        float_pos = [j for j, leaf in enumerate(state_leaves) if _is_float(leaf)]
        live_pos = {float_pos[j] for j in live_idx}
        kept = [j for j, leaf in enumerate(state_leaves) if not _is_float(leaf) or j in live_pos]
        state_def = jax.tree_util.tree_structure(state)

        def unkept(leaves: list, n: int) -> list:
            it = iter(leaves)
            return [next(it) if j in kept else jnp.zeros((n,) + jnp.shape(leaf), leaf.dtype)
                    for j, leaf in enumerate(state_leaves)]

        def field_at(i: int, k: Array) -> Callable[[list, Any], tuple]:
            """The closed loop at stage i of step k, batched: (per-trajectory copies of the
            shared variables, stage point) -> ((sdot, cdot), (u_raw, u_app))."""
            def field(sv: list, p: Any) -> tuple:
                def one(sv1: list, c1: list, p1: Any) -> tuple:
                    full = list(values)
                    for q, v in zip(const_idx, c1, strict=True):
                        full[q] = v
                    for q, v in zip(var_idx, sv1, strict=True):
                        full[q] = v
                    sdot, cdot, u_raw, u_app = step.stage(arg_def.unflatten(full), p1, i, k)
                    return ((sdot, cdot), (u_raw, u_app))

                return jax.vmap(one, in_axes=(stage_axes, -1, -1), out_axes=-1)(
                    sv, consts, p)
            return field

        def back(carry: tuple, xs: tuple) -> tuple:
            lam, d_vs, d_svars = carry
            st, k, alive_new = xs
            svars = stage_vars()
            inst = step.instant(args0, st, k)
            # RK4 again from the step's start: the stage points 2-4 and the result. The
            # fields evaluated here are the primal parts of the stage vjps below, which XLA
            # computes once (cheaper than storing the points in the recomputation). Each
            # point is kept computed once: dozens of fused loops read the stage points, and
            # recomputed in each they would read the start and the slope instead of one array
            start = (st[0].s, st[0].c)
            ks_ = [(inst.sdot, inst.cdot)]
            points = [start]
            for i in (1, 2, 3):
                a = RK4_NEXT[i - 1] * h
                points.append(jax.tree_util.tree_map(
                    lambda d, x, a=a: _computed_once(x + a * d, x), ks_[-1], start))
                ks_.append(field_at(i, k)(svars, points[-1])[0])
            new = rk4_update(start, ks_, h)
            st_f, st_rebuild = _split(st)
            inst_f, inst_rebuild = _split(inst)
            new_f, new_rebuild = _split(new)

            def glue(vs: list, sf: list, inf: list, nf: list) -> list:
                out = step.glue(with_vars(vs), st_rebuild(sf), inst_rebuild(inf),
                                new_rebuild(nf), alive_new, k)
                out_f = _split(out)[0]
                return [out_f[j] for j in live_idx]

            _, glue_vjp = jax.vjp(glue, vs0, st_f, inst_f, new_f)
            d_glue, lam_st, lam_inst, lam_new = glue_vjp(lam)
            lam_st = st_rebuild(lam_st)
            lam_inst = inst_rebuild(lam_inst)
            lam_new = new_rebuild(lam_new)
            # the four stages in reverse, written out (i static); each stage's point
            # cotangent g_i is computed once (``_computed_once``): without that XLA fuses the
            # stages' backward passes into each other, recomputing each inside the next; a
            # loop over the stages would prevent that too, at the cost of the loop's own
            # kernels and of stacking the points
            g_next = jax.tree_util.tree_map(jnp.zeros_like, start)
            g_sum = g_next
            for i in (3, 2, 1, 0):
                lam_rk = _add(_scale(h * weights[i], lam_new), _scale(h * nexts[i], g_next))
                if i == 0:  # stage 1 is also the step's instant (record, metrics)
                    lam_k = _add(lam_rk, (lam_inst.sdot, lam_inst.cdot))
                    lam_u = (lam_inst.u_raw, lam_inst.u_app)
                else:
                    lam_k = lam_rk
                    lam_u = (jnp.zeros_like(lam_inst.u_raw), jnp.zeros_like(lam_inst.u_app))
                kk, field_vjp = jax.vjp(field_at(i, k), svars, points[i])
                d_i, g = field_vjp((lam_k, lam_u))
                g = (tuple(v if j in step.short_rows else _computed_once(v, v)
                           for j, v in enumerate(g[0])) if isinstance(g[0], tuple)
                     else _computed_once(g[0], g[0]),
                     jax.tree_util.tree_map(lambda v: _computed_once(v, v), g[1]))
                if h_pos is not None:
                    # h in RK4's weights: d/dh of h (b_i k_i . lambda_new + a_i k_i . g_next)
                    d_i = list(d_i)
                    d_i[h_pos] = d_i[h_pos] + _dot_rows(lam_rk, kk[0]) / h
                g_next, g_sum, d_svars = g, _add(g_sum, g), _add(d_svars, d_i)
            d_vs = _add(d_vs, d_glue)
            carry_ct = lam_st[0]._replace(
                s=_add(_add(lam_st[0].s, lam_new[0]), g_sum[0]),
                c=_add(_add(lam_st[0].c, lam_new[1]), g_sum[1]))
            lam_prev = _split((carry_ct, lam_st[1]))[0]
            return ([lam_prev[j] for j in live_idx], d_vs, d_svars), None

        def back_chunk(carry: tuple, xs: tuple) -> tuple:
            start_state, ks = xs

            def recompute(st: Any, k: Array) -> tuple:
                new = step.parts(args0, st, k)
                leaves = jax.tree_util.tree_leaves(st)
                return new, [leaves[j] for j in kept]

            last, kept_leaves = jax.lax.scan(recompute, start_state, ks)
            states = jax.tree_util.tree_unflatten(state_def, unkept(kept_leaves, ks.shape[0]))
            alive_next = jnp.concatenate([states[0].alive[1:], last[0].alive[None]], axis=0)
            carry, _ = jax.lax.scan(back, carry, (states, ks, alive_next), reverse=True)
            return carry, None

        d0 = [jnp.zeros_like(v) for v in vs0]
        (lam, d_vs, d_svars), _ = jax.lax.scan(
            back_chunk, (lam0, d0, [jnp.zeros_like(v) for v in stage_vars()]), (starts, steps),
            reverse=True)
        d_vs = [d + (jnp.sum(e) if r else e)
                for d, e, r in zip(d_vs, d_svars, as_row, strict=True)]
        arg_ct: list = [None] * n_args
        for i, d in zip(var_idx, d_vs, strict=True):
            arg_ct[i] = d
        full: list[Any] = [None] * len(state_f)
        for j, v in zip(live_idx, lam, strict=True):
            full[j] = v
        it = iter(full)
        state_ct = [next(it) if _is_float(leaf) else None for leaf in state_leaves]
        return arg_ct, jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(state),
                                                    state_ct), None

    rollout.defvjp(fwd, bwd, symbolic_zeros=True)

    def body(state: Any, steps: Array) -> Any:
        return rollout(arg_leaves, state, steps)

    return body
