"""Gradient-based tuning of the FAS controller's design: eigenvalues, eps per channel, mu and
the Lyapunov weights Q_x, Q_z, with Condition 1 kept by construction.

The tuned parameters are an unconstrained vector mapped onto designs that satisfy Condition 1
(:class:`PoleMap`); the objective is the mean over a batch of sampled scenarios of composable
loss terms (:mod:`tuning.losses`) computed from differentiable rollouts, with the input bound
as an augmented-Lagrangian constraint; optax descends it with checkpoints (:func:`train`);
:mod:`tuning.race` races it against CMA-ES and a (1+1)-ES at the same budget;
:mod:`tuning.robust` tunes against worst cases found by :mod:`fasjax.falsify`; :func:`tune`
runs the whole job of ``fasjax tune``.
"""

from . import losses, race, robust
from .baseline import cma_es, random_search, run_baseline
from .checkpoint import TrainState
from .optimize import OPTIMIZERS, SCHEDULES, NonFiniteError, make_optimizer, train
from .params import PoleMap
from .problem import Problem, base_config, build_problem, sample_batch
from .run import TuneResult, tune
from .spec import Spec, load_spec, spec_from_dict, spec_hash

__all__ = [
    "losses", "race", "robust", "cma_es", "random_search", "run_baseline", "TrainState",
    "OPTIMIZERS", "SCHEDULES", "NonFiniteError", "make_optimizer", "train", "PoleMap",
    "Problem", "base_config", "build_problem", "sample_batch", "TuneResult", "tune", "Spec",
    "load_spec", "spec_from_dict", "spec_hash",
]
