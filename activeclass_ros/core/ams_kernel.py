"""The compiled CB-AMS kernel (paper Algorithm 2): the recursion as a resumable explicit stack.

:func:`cbams_kernel` is :func:`~activeclass_ros.core.reference_ams.cb_ams` rewritten for
numba: the recursion ``CB-AMS(q', N, i + 1)`` becomes a push on :attr:`AMSWalk.stack`, the
loop state of every node on the stack lives in :class:`AMSMemo` (its last sampled action
and child wait in ``pending_action`` / ``pending_child`` while the child's estimate is
computed), and the kernel pauses (protocol of :mod:`~activeclass_ros.core.kernels`) for an
enumeration or a fresh block of uniform numbers.  Same stream, same order: same estimates as
the reference (``test_reference_algorithms.py``).  :class:`~activeclass_ros.core.ams.CBAMSPlanner`
drives it.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .belief_graph import NOT_EXPANDED, GraphArrays
from .outcome import GOAL_CODE, OPEN_CODE
from .kernels import (DONE, NEED_EXPANSION, NEED_RANDOM, Uniforms, backup_action_values, best_mean, njit,
                      sample_child, ucb1_action)

#: Indices into :attr:`AMSWalk.progress`: the depth of the node being sampled (-1: the
#: stack is empty, the root is done) and the samples drawn so far by this plan call.
DEPTH, DRAWS = 0, 1


class AMSMemo(NamedTuple):
    """Per graph node: the memoised estimates and the state of its sampling loop."""

    drawn: np.ndarray  # n: samples drawn at the node (Alg. 2 lines 9-20)
    count: np.ndarray  # N(q, a)
    total: np.ndarray  # Q(q, a): the sum of the sampled estimates
    value: np.ndarray  # P~(q), NaN until the node is finished (line 21); terminal nodes hold 1 or 0
    pending_action: np.ndarray  # the action of the last sample, while its child is estimated
    pending_child: np.ndarray  # that child, -1 when no sample waits


class AMSWalk(NamedTuple):
    """The explicit recursion stack, resumable across pauses."""

    stack: np.ndarray  # graph node at each depth (horizon + 2 entries)
    progress: np.ndarray  # [DEPTH, DRAWS]
    request: np.ndarray  # (g, a) to enumerate, set with NEED_EXPANSION


class AMSSettings(NamedTuple):
    """``N_i`` (one for every stage), UCB1's exploration constant and the estimator of line 21."""

    samples: int
    exploration: float
    paper_average: bool  # True: P~ = (1/N_i) sum_a Q(q, a)
    bellman_backup: bool  # True: max_a sum_k p_k P~(q'_k) / sum_k p_k over the memoised children;
    # neither: max_a Q(q, a) / N(q, a)


@njit(cache=True)
def _sum(values):
    """``values.sum()`` in index order, written out (numba's own ``sum`` and ``max`` make loading
    the kernel import numba's array maths and scipy, core/jit.py)."""
    total = 0.0
    for v in values:
        total += v
    return total


@njit(cache=True)
def _largest(values):
    """``values.max()`` of a non-empty array without NaN, written out (see :func:`_sum`)."""
    best = values[0]
    for v in values:
        if v > best:
            best = v
    return best


@njit(cache=True)
def cbams_kernel(graph_fields, memo_fields, walk_fields, uniforms_fields, settings_fields, draw_limit):
    """Run Algorithm 2 on the node stack until it is empty, ``draw_limit`` samples were drawn or a pause
    (the records arrive as plain tuples, :func:`~activeclass_ros.core.kernels.plain`, and are named here)."""
    graph, memo, walk = GraphArrays(*graph_fields), AMSMemo(*memo_fields), AMSWalk(*walk_fields)
    uniforms, settings = Uniforms(*uniforms_fields), AMSSettings(*settings_fields)
    stack, progress, request = walk.stack, walk.progress, walk.request
    cursor = uniforms.cursor
    backed_up = np.empty(graph.first_edge.shape[1])  # per-action values of the Bellman backup
    while progress[DEPTH] >= 0 and progress[DRAWS] < draw_limit:
        depth = progress[DEPTH]
        g = stack[depth]
        c = memo.pending_child[g]
        if c >= 0:  # the last sample of g waits for the estimate of its child c
            if np.isnan(memo.value[c]):
                if graph.outcome[c] != OPEN_CODE:  # lines 3-8
                    memo.value[c] = 1.0 if graph.outcome[c] == GOAL_CODE else 0.0
                else:  # recurse: CB-AMS(q', N, i + 1)
                    stack[depth + 1] = c
                    progress[DEPTH] = depth + 1
                    continue
            a = memo.pending_action[g]
            memo.count[g, a] += 1
            memo.total[g, a] += memo.value[c]
            memo.drawn[g] += 1
            memo.pending_child[g] = -1
        a = ucb1_action(graph.first_edge, memo.count, memo.total, g, memo.drawn[g], settings.exploration)
        if memo.count[g, a] > 0 and memo.drawn[g] >= settings.samples:  # lines 21-22
            if settings.paper_average:
                memo.value[g] = _sum(memo.total[g]) / memo.drawn[g]
            elif settings.bellman_backup:
                backup_action_values(graph, memo.value, g, backed_up)
                memo.value[g] = _largest(backed_up)
            else:
                memo.value[g] = best_mean(memo.count, memo.total, g)
            progress[DEPTH] = depth - 1
            continue
        if graph.first_edge[g, a] == NOT_EXPANDED:
            request[0], request[1] = g, a
            return NEED_EXPANSION
        if cursor[0] == len(uniforms.buffer):
            return NEED_RANDOM
        memo.pending_child[g] = sample_child(graph, g, a, uniforms.buffer[cursor[0]])
        memo.pending_action[g] = a
        cursor[0] += 1
        progress[DRAWS] += 1
    return DONE
