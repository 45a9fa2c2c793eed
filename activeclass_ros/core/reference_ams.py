"""CB-AMS (paper Algorithm 2) as a plain recursion: the readable reference of the compiled kernel.

This is the algorithm of :mod:`~activeclass_ros.core.ams` written top-down, one function call
per ``CB-AMS(q, N_i, i)``, for reading and for testing the kernel
(:func:`~activeclass_ros.core.ams_kernel.cbams_kernel`, an explicit-stack state machine)
against it: it draws the same uniform numbers in the same order, so for a seed it builds the
same estimates (``test_reference_algorithms.py``).  It is far slower; planners use the kernel.

Nodes ``q = (s, b, e, i)`` are those of a :class:`~activeclass_ros.core.belief_graph.BeliefGraph`
(equal nodes merged), which enumerates each chance node once, with eqs. (1)-(3).  What the
code departs from the printed pseudocode in, each marked ``[departure]`` below (see
``docs/planners.md``):

* only affordable actions (``e + C(s, a) <= D``) are sampled: the paper also samples actions
  with ``e' > D``, whose estimate is 0 -- the maximum is the same and ``P~`` loses a known-zero arm;
* line 21 divides by the samples drawn, which equals ``N_i`` unless ``N_i`` is below the
  number of available actions (each is sampled once, lines 9-14);
* the default estimator (``"max"``) stores ``max_a Q(q, a) / N(q, a)`` instead of line 21's
  average ``(1/N_i) sum_a Q(q, a)`` (``"paper"``), which is biased low at every stage;
  ``"backup"`` stores ``max_a sum_k p_k P~(q'_k) / sum_k p_k`` over the children already
  estimated (the chance node's distribution is cached, so the sampled frequencies are replaced
  by the probabilities of eq. (1));
* one ``N`` serves every stage (``N_i = N``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .belief_graph import UNAVAILABLE, BeliefGraph
from .kernels import UniformStream
from .outcome import Outcome


@dataclass
class Memo:
    """What CB-AMS keeps per node: "we also store the calculated values of ``P~_i^{N_i}(q)``"."""

    value: dict[int, float] = field(default_factory=dict)  # P~(q) of the finished nodes
    count: dict[int, np.ndarray] = field(default_factory=dict)  # N(q, a)
    total: dict[int, np.ndarray] = field(default_factory=dict)  # Q(q, a): the sum of the sampled estimates


def cb_ams(graph: BeliefGraph, q: int, samples: int, memo: Memo, uniforms: UniformStream,
           exploration: float = 1.0, estimator: str = "max") -> float:
    """``CB-AMS(q, N_i, i)``: the estimate ``P~_i^{N_i}(q)`` of ``P_max(B_safe U^{<=H-i} G)`` from node ``q``."""
    outcome = Outcome(int(graph.outcome[q]))
    if outcome != Outcome.OPEN:  # lines 3-8: 1 in G; 0 outside B_safe, at i = H, or with no affordable action
        return outcome.value_of_node
    if q in memo.value:  # a node sampled again returns its stored estimate
        return memo.value[q]
    actions = np.flatnonzero(graph.first_edge[q] != UNAVAILABLE)  # [departure] the affordable actions only
    count = memo.count[q] = np.zeros(graph.n_actions, dtype=np.int64)  # N(q, a)
    total = memo.total[q] = np.zeros(graph.n_actions)  # Q(q, a)
    n = 0  # samples drawn at q
    while True:
        a = ucb1(actions, count, total / np.maximum(count, 1), n, exploration)  # lines 9-14, then 15-20
        if count[a] > 0 and n >= samples:  # every action sampled once and n = N_i [departure: n >= N_i]
            break
        q_next = graph.draw_child(q, a, uniforms.next())  # q' ~ P(. | q, a): eq. (1), belief eq. (2), cost eq. (3)
        total[a] += cb_ams(graph, q_next, samples, memo, uniforms, exploration, estimator)  # lines 12-13, 18-19
        count[a] += 1
        n += 1
    if estimator == "paper":  # line 21: P~(q) = (1 / N_i) sum_a Q(q, a)
        memo.value[q] = float(total.sum() / n)
    elif estimator == "backup":  # [departure] the DP's backup over the memoised children
        memo.value[q] = max(backed_up(graph, q, a, memo) for a in actions)
    else:  # [departure] the value of the extracted policy's action, max_a Q(q, a) / N(q, a)
        memo.value[q] = max(float(total[a] / count[a]) for a in actions if count[a] > 0)
    return memo.value[q]  # line 22


def backed_up(graph: BeliefGraph, q: int, a: int, memo: Memo) -> float:
    """``sum_k p_k V(q'_k) / sum_k p_k`` over the children ``q'_k`` of ``(q, a)`` whose value is known:
    terminal (1 in ``G``, else 0) or memoised; ``-inf`` if none is (the DP of Section 4.1, partial)."""
    children, cumulative = graph.chance_node(q, a)
    weighted = mass = 0.0
    for k, child in enumerate(children.tolist()):
        outcome = Outcome(int(graph.outcome[child]))
        if outcome != Outcome.OPEN:
            value = outcome.value_of_node
        elif child in memo.value:
            value = memo.value[child]
        else:
            continue
        p = float(cumulative[k]) - (float(cumulative[k - 1]) if k else 0.0)  # eq. (1)
        weighted += p * value
        mass += p
    return weighted / mass if mass > 0.0 else -math.inf


def ucb1(actions: np.ndarray, count: np.ndarray, mean: np.ndarray, n: int, exploration: float) -> int:
    """An untried action (lowest index; Alg. 2 lines 9-14), else UCB1 ``argmax_a mean(a) + c sqrt(2 ln n / N(a))``
    (Alg. 2 line 16, Alg. 3 Select; ``c = 1`` is the paper's; ties go to the lowest index)."""
    untried = [int(a) for a in actions if count[a] == 0]
    if untried:
        return untried[0]
    scores = [mean[a] + exploration * math.sqrt(2.0 * math.log(n) / count[a]) for a in actions]
    return int(actions[int(np.argmax(scores))])
