"""Cost-bounded adaptive multi-stage sampling, CB-AMS (paper Algorithm 2, after Chang et al. 2005).

``CB-AMS(q, N_i, i)`` estimates ``P_max(B_safe U^{<=H-i} G)`` from the belief node ``q``:

* lines 3-8: a terminal node returns its value -- 1 in ``G``, 0 outside ``B_safe`` or with
  no step left (``i = H``) or no affordable action (every ``e + C(s, a) > D``);
* lines 9-14: every available action is sampled once: draw ``q' ~ P(. | q, a)`` (eq. (1),
  posterior eq. (2), cost eq. (3)) and add ``CB-AMS(q', N_{i+1}, i+1)`` to ``Q(q, a)``;
* lines 15-20: while ``n < N_i``: take ``a* = argmax_a Q(q,a)/N(q,a) + sqrt(2 ln n / N(q,a))``
  (UCB1), sample ``q'`` under ``a*`` and add its estimate to ``Q(q, a*)``;
* lines 21-22: return ``P~(q) = (1/N_i) sum_a Q(q, a)``.

The value of each visited node is memoised (the paper: "we also store the calculated values
of ``P~_i^{N_i}(q)`` to avoid recomputing them"): a node sampled again returns its stored
estimate.  Nodes are those of a :class:`~activeclass_ros.core.belief_graph.BeliefGraph`
(equal ``(s, b, e, i)`` merged), and the recursion runs in a compiled kernel with an
explicit stack.

**Bias, and the three estimators.** ``P~`` averages *all* samples, including the
``O(ln N_i)`` spent on suboptimal actions, so at every stage it is pulled below
``max_a Q(q,a)/N(q,a)`` and the shortfall compounds over the ``H`` stages: it
underestimates ``P_max`` for finite ``N_i`` (Theorem 1 gives the limit only).  On the
medical example (``H = 6``, ``mu* = 0.7588``) it returns about 0.67 at ``N_i = 300`` and
0.70 at ``N_i = 1000``.  ``estimator="paper"`` implements it as printed.  The default,
``estimator="max"``, stores at each finished node the largest per-action mean instead --
the value of the extracted policy's action, the quantity the DP of Section 4.1 propagates
-- which is biased slightly *upwards* (a maximum over noisy means) and returns about 0.77
at ``N_i = 300``.  ``estimator="backup"`` stores the Bellman backup of the DP instead,
``max_a sum_k p_k P~(q'_k) / sum_k p_k`` over the children ``q'_k`` of ``(q, a)`` already
estimated (or terminal): the chance node's distribution (eq. (1)) is cached in the belief
graph, so the sampled frequencies of the children are replaced by their probabilities, and a
node whose children were all estimated gets no sampling noise from its own stage.  All three
sample by UCB1 over the stored child values; only what a node stores differs.  The policy is
the argmax of the per-action means ``Q(q,a)/N(q,a)``, with ``"backup"`` the argmax of the
backed-up values (the paper's ``mu_i(q) = argmax_a sum P P~``); equal values go to the
problem's ``default_action`` when it is among them, else to a random one (the planner's
seeded stream).  The estimator comparison against ``mu*`` as ``N_i`` grows is
``activeclass experiment convergence`` (``docs/REPRODUCTION.md``).

**Interval.**  Every answer carries ``stats["interval"]``: bounds on ``P_max`` at the root
from the DP over the explored graph (terminal nodes at their value, an action whose
successors are not enumerated yet anywhere in ``[0, 1]``).  When the explored graph is
closed -- every open node reached has all its affordable actions enumerated -- the bounds
meet, ``stats["closed"]`` is true and ``stats["exact_value"]`` is ``P_max`` (the medical
example's 1,280-node graph is closed after the first decision from ``N_i = 30`` on).

Departures, all documented: only affordable actions are sampled (the paper also samples
actions with ``e' > D`` whose estimate is 0: the maximum is the same, and ``P~`` loses a
known-zero arm); ``P~`` divides by the number of samples drawn, which equals ``N_i`` unless
``N_i`` is below the number of available actions; one ``N`` serves every stage.

Online (receding horizon) the memo is kept for the episode: at the next decision the reached
node's stored estimate and action means give the action at once (the paper's
``mu_i(q) = argmax_a ...`` extraction).  A deadline stops the sampling early; the unfinished
node loops are resumed by the next call that needs them, and ``stats["complete"]`` says whether
the root's estimate is final.
"""

from __future__ import annotations

import time

import numpy as np

from .ams_kernel import DEPTH, DRAWS, AMSSettings, AMSWalk, cbams_kernel
from .belief_graph import UNAVAILABLE, GraphArrays, resized
from .kernels import NEED_EXPANSION, NEED_RANDOM, backup_action_values, explored_bounds, plain
from .planner import PlanResult
from .problem import ClassificationProblem, Node
from .sampling import SamplingPlanner
from .solvers import ESTIMATORS

#: Samples drawn between two looks at the clock when a deadline is set.
_DRAWS_PER_CLOCK = 20_000
#: The draw limit of a kernel call without a deadline: none.
_NO_DRAW_LIMIT = np.iinfo(np.int64).max


class CBAMSPlanner(SamplingPlanner):
    """Algorithm 2 with ``N_i = samples`` at every stage; memoised values; UCB1 exploration.

    ``estimator`` is what a finished node stores and returns: ``"max"`` (default) the largest
    per-action mean, ``"paper"`` the paper's average over all samples (line 21), ``"backup"``
    the Bellman backup over the memoised children (the policy is then its argmax).
    """

    name = "ams"
    sample_unit = "sample per stage"

    def __init__(self, problem: ClassificationProblem, samples: int = 300, seed: int | None = 0,
                 time_limit: float | None = None, exploration: float = 1.0, estimator: str = "max"):
        if estimator not in ESTIMATORS:
            raise ValueError(f"unknown CB-AMS estimator {estimator!r} (choose from {', '.join(ESTIMATORS)})")
        self.estimator = estimator
        super().__init__(problem, samples, seed, time_limit, exploration)
        self._stack = np.zeros(problem.horizon + 2, dtype=np.int64)
        self.reset()
        self._run_kernel(*self._decision_records(self._progress()), 0)  # compile (or load) the kernel now

    def reset(self, seed: int | None = None) -> None:
        """New episode: forget the memoised estimates (keep the graph); reseed when ``seed`` is given."""
        if seed is not None:
            self._seed(seed)
        self.graph.trim()
        n, a = self.graph.capacity, self.problem.n_actions
        self.drawn = np.zeros(n, dtype=np.int64)
        self.count = np.zeros((n, a), dtype=np.int64)
        self.total = np.zeros((n, a))
        self.value = np.full(n, np.nan)
        self.pending_action = np.zeros(n, dtype=np.int64)
        self.pending_child = np.full(n, -1, dtype=np.int64)

    def _plan(self, node: Node, deadline: float | None) -> PlanResult:
        if deadline is None and self.time_limit is not None:
            deadline = time.perf_counter() + self.time_limit
        root = self.graph.node_id(node)
        self._grow()
        progress = self._progress()
        walk, settings = self._decision_records(progress)
        if np.isnan(self.value[root]):
            progress[DEPTH], self._stack[0] = 0, root
        while progress[DEPTH] >= 0:
            limit = _NO_DRAW_LIMIT if deadline is None else progress[DRAWS] + _DRAWS_PER_CLOCK
            code = self._run_kernel(walk, settings, limit)
            if code == NEED_EXPANSION:
                self.graph.expand(int(self._request[0]), int(self._request[1]))
                self._grow()
            elif code == NEED_RANDOM:
                self.uniforms.refill()
            if deadline is not None and time.perf_counter() >= deadline and self.count[root].any():
                break
        return self._answer(node, root, int(progress[DRAWS]))

    @staticmethod
    def _progress() -> np.ndarray:
        """A fresh ``[DEPTH, DRAWS]``: nothing on the stack, no sample drawn."""
        return np.array([-1, 0], dtype=np.int64)

    def _decision_records(self, progress: np.ndarray) -> tuple[tuple, tuple]:
        """The kernel's :class:`AMSWalk` and :class:`AMSSettings` for one decision (plain tuples)."""
        settings = AMSSettings(int(self.samples), float(self.exploration), self.estimator == "paper",
                               self.estimator == "backup")
        return plain(AMSWalk(self._stack, progress, self._request)), plain(settings)

    def _run_kernel(self, walk: tuple, settings: tuple, draw_limit: int) -> int:
        memo = (self.drawn, self.count, self.total, self.value, self.pending_action,  # AMSMemo (a plain tuple:
                self.pending_child)  # the arrays grow with the graph, so it is built every call)
        return cbams_kernel(self.graph.kernel_arrays(), memo, walk, self.uniforms.arrays, settings, draw_limit)

    def _grow(self) -> None:
        """Grow the per-node memo with the graph."""
        n = self.graph.capacity
        self.drawn, self.count, self.total, self.pending_action = (
            resized(x, n, 0) for x in (self.drawn, self.count, self.total, self.pending_action))
        self.value, self.pending_child = resized(self.value, n, np.nan), resized(self.pending_child, n, -1)

    def _answer(self, node: Node, root: int, draws: int) -> PlanResult:
        """Policy extraction at ``root`` and the estimate with its interval.

        The action is the argmax of the per-action means, or with ``estimator="backup"`` of the
        backed-up ``sum_k p_k V(q'_k)`` (the paper's ``mu_i(q) = argmax_a sum P V``); ties go to
        the default policy's action when among them, else to a seeded random one.  ``stats["interval"]``
        bounds ``P_max`` at ``root`` by the DP over the explored graph
        (:func:`~activeclass_ros.core.kernels.explored_bounds`); when it is one point the explored
        graph is closed (``stats["closed"]``) and ``stats["exact_value"]`` is ``P_max`` itself.
        ``value`` is always the sampled estimate.
        """
        count, total = self.count[root], self.total[root]
        means = np.where(count > 0, total / np.maximum(count, 1), -np.inf)
        graph = self.graph.kernel_arrays()
        if self.estimator == "backup":
            scores = np.empty(self.problem.n_actions)
            backup_action_values(GraphArrays(*graph), self.value, root, scores)
            scores[count == 0] = -np.inf
        else:
            scores = means
        tied = np.flatnonzero(scores == scores.max())
        best = self._default_or_random(node, tied)
        best = self._random_among(tied) if best is None else best
        complete = not np.isnan(self.value[root])
        if complete:
            estimate = float(self.value[root])
        elif self.estimator == "paper":  # stopped by the deadline: the estimator over the samples so far
            estimate = float(total.sum() / count.sum())
        else:
            estimate = float(scores[best])
        lower, upper = explored_bounds(graph, root, self.problem.horizon + 1)
        interval = (float(lower[root]), float(upper[root]))
        closed = interval[0] == interval[1]
        available = self.graph.first_edge[root] != UNAVAILABLE
        stats = {
            "estimator": self.estimator,
            "complete": complete,
            "interval": interval,
            "closed": closed,
            "exact_value": interval[0] if closed else None,
            "action_values": [float(m) if c else None for m, c in zip(scores, count)],
            "action_visits": [int(c) if ok else None for c, ok in zip(count, available)],
            "memo_nodes": int(np.count_nonzero(~np.isnan(self.value[: self.graph.n_nodes]))),
            "graph_nodes": self.graph.n_nodes,
        }
        return PlanResult(best, estimate, draws, stats=stats)
