"""Worst-case disturbances found by gradient ascent through the rollout.

A Monte-Carlo sweep says how a controller behaves on typical disturbances; falsification
searches for the worst one in a bounded space (:class:`DisturbanceSpace`: Fourier series with
a peak bound per channel, optionally the true vehicle's mass and inertia and the initial
state in boxes) for properties such as the post-transient error, the input bound or Theorem
1's ellipsoid (:data:`PROPERTIES`). The differentiable, batched rollout lets a gradient
ascent climb the property's margin from several starts at once (by default stepping to the
vertex of the space that maximises its linearisation, :data:`OPTIMIZERS`); Monte Carlo,
CMA-ES and a (1+1)-ES search the same space at the same budget, so that the report compares
them::

    spec = load_spec("examples/falsify_paper.toml")
    result = falsify(spec, "results/falsify")     # or: fasjax falsify SPEC --out DIR
    result.worst["properties"][0]["cases"]["fas"]["objective_f64"]
"""

from ._objective import Evaluator, Objective
from ._properties import PROPERTIES, Property, objectives
from ._report import worst_trajectory
from ._result import FalsifyResult, MethodRun
from ._run import falsify, load_worst
from ._search import METHODS, OPTIMIZERS, run_method
from ._space import DisturbanceSpace, project_l1, spread_frequencies
from ._spec import load_spec, parse_spec, spec_from_dict

__all__ = ["DisturbanceSpace", "Evaluator", "FalsifyResult", "METHODS", "MethodRun",
           "OPTIMIZERS", "Objective", "PROPERTIES", "Property", "falsify", "load_spec",
           "load_worst", "objectives", "parse_spec", "project_l1", "run_method",
           "spec_from_dict", "spread_frequencies", "worst_trajectory"]
