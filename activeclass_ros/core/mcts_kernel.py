"""The compiled MCTS kernel (paper Algorithm 3, with the fixes of :mod:`~activeclass_ros.core.mcts`).

:func:`search_kernel` runs the four phases of
:func:`~activeclass_ros.core.reference_mcts.run_simulation` -- Select, Expand, Simulate
(the Rao-Blackwellised rollout, or a pause for the problem's rollout hook), Backpropagate --
as one resumable state machine: its position (phase, depth, rollout node and action, the
simulations finished) lives in :attr:`SearchState.progress`, the rollout's running return
and weight in :attr:`SearchState.rollout`, so it can pause (protocol of
:mod:`~activeclass_ros.core.kernels`, plus :data:`NEED_ROLLOUT`) and resume where it
stopped.  Same stream, same order: same statistics as the reference
(``test_reference_algorithms.py``).  :class:`~activeclass_ros.core.mcts.MCTSPlanner` drives it.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .belief_graph import NOT_EXPANDED, UNAVAILABLE, GraphArrays
from .kernels import DONE, NEED_EXPANSION, NEED_RANDOM, Uniforms, best_mean, njit, sample_child, ucb1_action
from .outcome import GOAL_CODE, OPEN_CODE

#: Indices into :attr:`SearchState.progress`.
PHASE, DEPTH, ROLLOUT_NODE, ROLLOUT_ACTION, FINISHED = range(5)
#: Values of ``progress[PHASE]``: selecting down the tree, rolling out from a new leaf, waiting
#: for the rollout hook's return.
SELECT, ROLLOUT, HOOKED = 0, 1, 2

#: Kernel return code (beside those of :mod:`~activeclass_ros.core.kernels`): the leaf
#: ``request[0]`` needs the problem's ``rollout`` hook; its return goes into ``rollout[RETURN]``.
NEED_ROLLOUT = 3
#: Indices into :attr:`SearchState.rollout`: the return collected so far, and the probability
#: that the rollout is still open (the weight of the next step's goal mass).
RETURN, WEIGHT = 0, 1


class TreeStats(NamedTuple):
    """Per graph node: the search statistics (transpositions: equal nodes share them)."""

    visits: np.ndarray  # n(q): passes through q, its expansion included
    count: np.ndarray  # N(q, a)
    total: np.ndarray  # N(q, a) Q(q, a)
    value: np.ndarray  # V(q): rollout return of a leaf; max_a Q(q, a) once expanded (bellman)


class SearchState(NamedTuple):
    """Where the search stands, resumable across pauses."""

    path_node: np.ndarray  # the nodes of the current simulation's path, root first
    path_action: np.ndarray  # the action taken at each of them
    progress: np.ndarray  # [PHASE, DEPTH, ROLLOUT_NODE, ROLLOUT_ACTION, FINISHED]
    rollout: np.ndarray  # [RETURN, WEIGHT]
    request: np.ndarray  # (g, a) to enumerate with NEED_EXPANSION; the leaf with NEED_ROLLOUT


class SearchSettings(NamedTuple):
    """UCB1's exploration constant, the backup, and whether the problem's rollout hook simulates."""

    exploration: float
    bellman: bool  # True: the partial Bellman backup; False: the running mean of returns
    hooked: bool


@njit(cache=True)
def search_kernel(graph_fields, stats_fields, state_fields, uniforms_fields, settings_fields, target):
    """Run simulations from ``path_node[0]`` until ``progress[FINISHED] == target`` or a pause; the
    records come as plain tuples (:func:`~activeclass_ros.core.kernels.plain`) and get their names back here."""
    graph, stats, uniforms = GraphArrays(*graph_fields), TreeStats(*stats_fields), Uniforms(*uniforms_fields)
    settings = SearchSettings(*settings_fields)
    path_node, path_action, progress, rollout, request = SearchState(*state_fields)
    outcome, first_edge, cursor = graph.outcome, graph.first_edge, uniforms.cursor
    while progress[FINISHED] < target:
        depth = progress[DEPTH]
        if progress[PHASE] == SELECT:
            g = path_node[depth]
            if outcome[g] != OPEN_CODE:  # a terminal node ends the simulation with its value
                reward = 1.0 if outcome[g] == GOAL_CODE else 0.0
            elif depth > 0 and stats.visits[g] == 0:  # Expand: g joins the tree; Simulate from it
                if settings.hooked:  # the problem's rollout hook simulates from g
                    request[0], progress[PHASE] = g, HOOKED
                    return NEED_ROLLOUT
                progress[PHASE], progress[ROLLOUT_NODE], progress[ROLLOUT_ACTION] = ROLLOUT, g, -1
                rollout[RETURN], rollout[WEIGHT] = 0.0, 1.0
                continue
            else:  # Select
                a = ucb1_action(first_edge, stats.count, stats.total, g, stats.visits[g], settings.exploration)
                if first_edge[g, a] == NOT_EXPANDED:
                    request[0], request[1] = g, a
                    return NEED_EXPANSION
                if cursor[0] == len(uniforms.buffer):
                    return NEED_RANDOM
                path_action[depth] = a
                path_node[depth + 1] = sample_child(graph, g, a, uniforms.buffer[cursor[0]])
                cursor[0] += 1
                progress[DEPTH] = depth + 1
                continue
        elif progress[PHASE] == HOOKED:  # the hook's return, written by the caller
            reward = rollout[RETURN]
        else:  # Simulate: one step of the random rollout from the open node r
            r = progress[ROLLOUT_NODE]
            if progress[ROLLOUT_ACTION] < 0:
                if cursor[0] == len(uniforms.buffer):
                    return NEED_RANDOM
                progress[ROLLOUT_ACTION] = random_action(first_edge, r, uniforms.buffer[cursor[0]])
                cursor[0] += 1
            a = progress[ROLLOUT_ACTION]
            if first_edge[r, a] == NOT_EXPANDED:
                request[0], request[1] = r, a
                return NEED_EXPANSION
            if cursor[0] == len(uniforms.buffer):
                return NEED_RANDOM
            goal_mass, open_mass = outcome_mass(graph, r, a)
            rollout[RETURN] += rollout[WEIGHT] * goal_mass
            rollout[WEIGHT] *= open_mass
            if open_mass > 0.0:
                progress[ROLLOUT_NODE] = open_child(graph, r, a, uniforms.buffer[cursor[0]] * open_mass)
                progress[ROLLOUT_ACTION] = -1
                cursor[0] += 1
                continue
            reward = rollout[RETURN]
        # Backpropagate from the leaf (now in the tree) to the root.
        leaf = path_node[depth]
        stats.visits[leaf] += 1
        stats.value[leaf] = reward
        for d in range(depth - 1, -1, -1):
            g, a = path_node[d], path_action[d]
            stats.count[g, a] += 1
            stats.visits[g] += 1
            if settings.bellman:
                q = partial_bellman(graph, stats, g, a)
                stats.total[g, a] = q * stats.count[g, a]
                stats.value[g] = best_mean(stats.count, stats.total, g)
            else:
                stats.total[g, a] += reward
        progress[PHASE], progress[DEPTH] = SELECT, 0
        progress[FINISHED] += 1
    return DONE


@njit(cache=True)
def random_action(first_edge, g, u):
    """The available action of node ``g`` that the uniform number ``u`` picks (uniformly)."""
    available = 0
    for a in range(first_edge.shape[1]):
        available += first_edge[g, a] != UNAVAILABLE
    pick = int(u * available)
    for a in range(first_edge.shape[1]):
        if first_edge[g, a] != UNAVAILABLE:
            if pick == 0:
                return a
            pick -= 1
    return -1


@njit(cache=True)
def outcome_mass(graph, g, a):
    """``(P(goal child), P(open child))`` of the chance node ``(g, a)``."""
    goal, open_, previous = 0.0, 0.0, 0.0
    for k in range(graph.first_edge[g, a], graph.first_edge[g, a] + graph.edge_count[g, a]):
        p, previous = graph.cumprob[k] - previous, graph.cumprob[k]
        if graph.outcome[graph.child[k]] == GOAL_CODE:
            goal += p
        elif graph.outcome[graph.child[k]] == OPEN_CODE:
            open_ += p
    return goal, open_


@njit(cache=True)
def open_child(graph, g, a, u):
    """The open child of ``(g, a)`` drawn with probability ``p_k / P(open)``, ``u`` uniform on ``[0, P(open))``."""
    picked, previous = -1, 0.0
    for k in range(graph.first_edge[g, a], graph.first_edge[g, a] + graph.edge_count[g, a]):
        p, previous = graph.cumprob[k] - previous, graph.cumprob[k]
        if graph.outcome[graph.child[k]] == OPEN_CODE:
            picked = graph.child[k]
            if u < p:
                break
            u -= p
    return picked


@njit(cache=True)
def partial_bellman(graph, stats, g, a):
    """``Q(g, a) = sum_k p_k V(c_k) / sum_k p_k`` over the children already valued (terminal or visited)."""
    mass, weighted, previous = 0.0, 0.0, 0.0
    for k in range(graph.first_edge[g, a], graph.first_edge[g, a] + graph.edge_count[g, a]):
        p, previous = graph.cumprob[k] - previous, graph.cumprob[k]
        c = graph.child[k]
        if graph.outcome[c] != OPEN_CODE:
            mass += p
            weighted += p if graph.outcome[c] == GOAL_CODE else 0.0
        elif stats.visits[c] > 0:
            mass += p
            weighted += p * stats.value[c]
    return weighted / mass
