"""Gradient-based tuning of the FAS controller's eigenvalues, eps and (optionally) mu.

The tuned parameters are an unconstrained vector mapped onto gains that satisfy Condition 1
by construction (:class:`PoleMap`); the loss is the mean over a batch of sampled scenarios
of composable terms (:mod:`tuning.losses`) computed from differentiable rollouts; optax
descends it with checkpoints (:func:`train`); :func:`tune` runs the whole job of
``fasjax tune``: training, derivative-free baselines, comparison with the paper's gains,
plots. See ``docs/readme_tuning.md``.
"""

from . import losses
from .baseline import cma_es, random_search, run_baseline
from .checkpoint import TrainState
from .optimize import OPTIMIZERS, SCHEDULES, NonFiniteError, make_optimizer, train
from .params import PoleMap
from .problem import Problem, base_config, build_problem, sample_batch
from .run import TuneResult, tune
from .spec import Spec, load_spec, spec_from_dict, spec_hash

__all__ = [
    "losses", "cma_es", "random_search", "run_baseline", "TrainState", "OPTIMIZERS",
    "SCHEDULES", "NonFiniteError", "make_optimizer", "train", "PoleMap", "Problem",
    "base_config", "build_problem", "sample_batch", "TuneResult", "tune", "Spec",
    "load_spec", "spec_from_dict", "spec_hash",
]
