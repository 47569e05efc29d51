"""Checkpoints of a tuning run: optimiser state, parameters and history in one atomic ``.npz``.

The optax state is a pytree of arrays. Its leaves are saved in order (``opt_000``, ...); the
structure is not saved but rebuilt from the spec (``optimizer.init(theta0)``), and the saved
leaves are checked against it (count, shapes, dtypes) before they are put back. Each file
holds the hash of the spec that wrote it (a checkpoint from another spec is refused) and a
SHA-256 of its contents: a damaged checkpoint is set aside and the previous one, kept beside
it, resumes the run (training is deterministic, so the result is the same).
"""

from __future__ import annotations

import dataclasses
import math
import os
import pathlib
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from fasjax._folder import NPZ_ERRORS, read_npz, write_npz
from fasjax.errors import ResultsFolderError

FORMAT = "fasjax-tune-checkpoint/1"


@dataclasses.dataclass
class TrainState:
    """Everything the training loop needs to continue exactly where it stopped.

    Attributes:
        iteration: the next iteration to run.
        theta: current parameters. opt_state: the optax state at theta.
        trust: factor on the optimiser's step (halved after a rejected step).
        rejections: consecutive rejected steps. accepted: accepted steps so far.
        best_theta, best_loss, best_iteration: the best iterate seen.
        improved_at: iteration of the last improvement by more than rel_tol (convergence).
        stop_reason: "" while running, else why the run stopped.
        history: column name -> list of floats, one entry per iteration run.
        multipliers: (B,) the augmented Lagrangian's multipliers.
        best_merit, best_feasible: the best iterate's loss plus quadratic penalty, and whether
            it kept every input bound.
        gradient_cost: rollouts a gradient of one trajectory costs (for the budget).
        calls: rollouts spent so far (gradients at their cost, line-search trials at one).
    """

    iteration: int
    theta: np.ndarray
    opt_state: Any
    trust: float = 1.0
    rejections: int = 0
    accepted: int = 0
    best_theta: np.ndarray | None = None
    best_loss: float = math.inf
    best_iteration: int = -1
    improved_at: int = 0
    stop_reason: str = ""
    history: dict[str, list[float]] = dataclasses.field(default_factory=dict)
    multipliers: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))
    best_merit: float = math.inf
    best_feasible: bool = False
    gradient_cost: float = 1.0
    calls: float = 0.0


_SCALARS = ("iteration", "trust", "rejections", "accepted", "best_loss", "best_iteration",
            "improved_at", "best_merit", "best_feasible", "gradient_cost", "calls")


def save(path: str | pathlib.Path, state: TrainState, spec_hash: str) -> None:
    """Write ``state`` atomically to ``path`` (checksummed); the checkpoint it replaces is
    kept as ``*.prev.npz``, the state a damaged checkpoint falls back to."""
    path = pathlib.Path(path)
    arrays: dict[str, Any] = {"format": np.asarray(FORMAT), "spec_hash": np.asarray(spec_hash),
                              "theta": np.asarray(state.theta, np.float64),
                              "stop_reason": np.asarray(state.stop_reason)}
    arrays["multipliers"] = np.asarray(state.multipliers, np.float64)
    arrays["best_theta"] = np.asarray(
        state.theta if state.best_theta is None else state.best_theta, np.float64)
    for name in _SCALARS:
        arrays[name] = np.asarray(getattr(state, name))
    leaves = jax.tree_util.tree_leaves(state.opt_state)
    arrays["n_opt"] = np.asarray(len(leaves))
    for i, leaf in enumerate(leaves):
        arrays[f"opt_{i:03d}"] = np.asarray(leaf)
    cols = list(state.history)
    arrays["history_columns"] = np.asarray(cols, dtype=str)
    for c in cols:
        arrays[f"history/{c}"] = np.asarray(state.history[c], np.float64)
    if read_npz(path, set_aside=False) is not None:  # keep the last good one (a hard link)
        link = previous(path).with_suffix(".tmp")
        link.unlink(missing_ok=True)
        os.link(path, link)
        os.replace(link, previous(path))
    write_npz(path, arrays)


def resumable(path: str | pathlib.Path) -> bool:
    """Whether the checkpoint ``path`` or the one kept before it reads back whole (without
    setting a damaged one aside: :func:`load` does that)."""
    return any(read_npz(p, set_aside=False) is not None for p in (pathlib.Path(path),
                                                                    previous(path)))


def previous(path: str | pathlib.Path) -> pathlib.Path:
    """Where the checkpoint before ``path`` is kept."""
    path = pathlib.Path(path)
    return path.with_name(path.stem + ".prev.npz")


def read_hash(path: str | pathlib.Path) -> str:
    """The spec hash a checkpoint (or baseline cache) was written with."""
    with np.load(path, allow_pickle=False) as z:
        return str(z["spec_hash"])


def check_hash(path: str | pathlib.Path, spec_hash: str, differences: str = "") -> None:
    """Raise :class:`~fasjax.errors.ResultsFolderError` if ``path`` was written for another
    spec (``differences``: what differs, when the folder's record tells); a damaged file is
    left to :func:`load`, which sets it aside."""
    try:
        found = read_hash(path)
    except NPZ_ERRORS:
        return
    if found != spec_hash:
        what = f"; {differences}" if differences else ""
        raise ResultsFolderError(
            f"the checkpoint {str(path)!r} was written for another spec (hash {found[:12]}, "
            f"this spec has hash {spec_hash[:12]}{what}); use another --out directory, or "
            "--fresh to discard it and start over")


def load(path: str | pathlib.Path, spec_hash: str, template: Any) -> TrainState | None:
    """The state of the checkpoint ``path`` written for ``spec_hash`` (``template`` is
    ``optimizer.init(theta0)``: it gives the optax state's structure). A truncated, altered
    or otherwise damaged file is set aside (``*.bad``) and the previous checkpoint used;
    None if there is none that reads back whole."""
    check_hash(path, spec_hash)
    for candidate in (pathlib.Path(path), previous(path)):
        z = read_npz(candidate)
        if z is not None:
            if str(z.get("spec_hash")) != spec_hash:
                raise ResultsFolderError(f"the checkpoint {str(candidate)!r} was written for "
                                         "another spec; use another --out directory, or "
                                         "--fresh to discard it")
            return _state(candidate, z, template)
    return None


def _state(path: pathlib.Path, z: dict[str, np.ndarray], template: Any) -> TrainState:
    if str(z["format"]) != FORMAT:
        raise ResultsFolderError(f"{str(path)!r} is not a {FORMAT} file")
    leaves, treedef = jax.tree_util.tree_flatten(template)
    n = int(z["n_opt"])
    if n != len(leaves):
        raise ResultsFolderError(f"{str(path)!r}: the optimiser state has {n} arrays, this "
                                 f"spec's optimiser {len(leaves)}; pass --fresh to start over")
    restored = []
    for i, ref in enumerate(leaves):
        a = z[f"opt_{i:03d}"]
        if a.shape != np.shape(ref) or a.dtype != np.asarray(ref).dtype:
            raise ResultsFolderError(f"{str(path)!r}: optimiser array {i} has shape {a.shape} "
                                     f"{a.dtype}, expected {np.shape(ref)} "
                                     f"{np.asarray(ref).dtype}")
        restored.append(jnp.asarray(a))
    cols = [str(c) for c in z["history_columns"]]
    return TrainState(
        iteration=int(z["iteration"]), theta=np.array(z["theta"]),
        opt_state=jax.tree_util.tree_unflatten(treedef, restored),
        trust=float(z["trust"]), rejections=int(z["rejections"]),
        accepted=int(z["accepted"]), best_theta=np.array(z["best_theta"]),
        best_loss=float(z["best_loss"]), best_iteration=int(z["best_iteration"]),
        improved_at=int(z["improved_at"]), stop_reason=str(z["stop_reason"]),
        history={c: [float(v) for v in z[f"history/{c}"]] for c in cols},
        multipliers=np.array(z["multipliers"]), best_merit=float(z["best_merit"]),
        best_feasible=bool(z["best_feasible"]), gradient_cost=float(z["gradient_cost"]),
        calls=float(z["calls"]))
