"""The exact min-sum assignment the baselines and the benchmark's path reference share."""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import cdist


def min_sum_targets(start: np.ndarray, end: np.ndarray, metric: str = "euclidean") -> np.ndarray:
    """(n,) target row per drone minimising the sum of ``metric`` distances (scipy.spatial.distance names).

    Subtracting each column's and then each row's minimum changes no assignment's ranking, but the
    dense solver finishes far sooner on these geometric costs: about 27 s at 5,000 drones, where
    the unreduced matrix ran for minutes (planner.capped_assignment does the same).
    """
    cost = cdist(start, end, metric)
    cost -= cost.min(axis=0, keepdims=True)
    cost -= cost.min(axis=1, keepdims=True)
    return linear_sum_assignment(cost)[1]
