"""The wildlife domain's compiled kernels (numba): detections, eq. (2), expansion, the default policy.

Used by :class:`~activeclass_ros.domains.wildlife.WildlifeProblem`; see its module for the
world they simulate.  Models are ``m = 2 t_1 + t_2`` and observations ``z = 2 o_1 + o_2``, with
type 0 = kangaroo, 1 = other.
"""

from __future__ import annotations

import numpy as np

from ..core.kernels import njit


@njit(cache=True)
def _pair_accuracy(uav, animal, n_cols, reach, offset_accuracy, between, between_valid, blocked):
    """Detection accuracy of one (UAV cell, animal cell) pair: the offset's ``acc(d)``, or 0.5
    out of range or when an obstacle lies strictly between them on the Bresenham line."""
    ur, uc = uav // n_cols, uav % n_cols
    dr, dc = animal // n_cols - ur, animal % n_cols - uc
    if abs(dr) > reach or abs(dc) > reach:
        return 0.5
    k = (dr + reach) * (2 * reach + 1) + dc + reach
    for i in range(between.shape[1]):
        if between_valid[k, i] and blocked[ur + between[k, i, 0], uc + between[k, i, 1]]:
            return 0.5
    return offset_accuracy[k]


@njit(cache=True)
def _accuracies(uav, animal, n_cols, reach, offset_accuracy, between, between_valid, blocked):
    out = np.empty(len(uav))
    for i in range(len(uav)):
        out[i] = _pair_accuracy(uav[i], animal[i], n_cols, reach, offset_accuracy, between, between_valid, blocked)
    return out


@njit(cache=True)
def _weights(belief, p1, p2, z, out):
    """``out[m] = b(m) O_m(z | s')`` for the accuracies ``p1, p2`` of the two animals; returns the sum."""
    x1 = p1 if z >> 1 == 0 else 1.0 - p1  # P(o_1 | kangaroo); P(o_1 | other) = 1 - x1
    x2 = p2 if z & 1 == 0 else 1.0 - p2
    out[0] = belief[0] * x1 * x2
    out[1] = belief[1] * x1 * (1.0 - x2)
    out[2] = belief[2] * (1.0 - x1) * x2
    out[3] = belief[3] * (1.0 - x1) * (1.0 - x2)
    return out[0] + out[1] + out[2] + out[3]


@njit(cache=True)
def _likelihood_table(acc):
    """``O_m(z | s')`` from the ``(n, 2)`` accuracies: ``(n, 4 models, 4 observations)``."""
    out = np.empty((len(acc), 4, 4))
    ones = np.ones(4)
    for i in range(len(acc)):
        for z in range(4):
            _weights(ones, acc[i, 0], acc[i, 1], z, out[i, :, z])
    return out


@njit(cache=True)
def _step(state, action, n_cells, uav_next, animal_next):
    """The deterministic successor state and the UAV and animal cells in it."""
    rest = state // n_cells
    uav = uav_next[state % n_cells, action]
    a1, a2 = animal_next[0, rest % (2 * n_cells)], animal_next[1, rest // (2 * n_cells)]
    return uav + n_cells * (a1 + 2 * n_cells * a2), uav, a1 // 2, a2 // 2


@njit(cache=True)
def _expand(states, beliefs, action, n_cells, uav_next, animal_next, n_cols, reach, offset_accuracy, between,
            between_valid, blocked):
    """:meth:`WildlifeProblem.expand`: ``(parent, prob, next_state, observation, posterior)``."""
    n = len(states)
    parent, prob = np.empty(4 * n, dtype=np.int64), np.empty(4 * n)
    next_state, observation = np.empty(4 * n, dtype=np.int64), np.empty(4 * n, dtype=np.int64)
    posterior = np.empty((4 * n, 4))
    k = 0
    for i in range(n):
        nxt, uav, c1, c2 = _step(states[i], action, n_cells, uav_next, animal_next)
        p1 = _pair_accuracy(uav, c1, n_cols, reach, offset_accuracy, between, between_valid, blocked)
        p2 = _pair_accuracy(uav, c2, n_cols, reach, offset_accuracy, between, between_valid, blocked)
        folded = (2.0 if p1 == 0.5 else 1.0) * (2.0 if p2 == 0.5 else 1.0)
        for z in range(4):
            if (p1 == 0.5 and z >> 1 == 1) or (p2 == 0.5 and z & 1 == 1):
                continue  # merged into the outcome that reports a kangaroo
            total = _weights(beliefs[i], p1, p2, z, posterior[k])
            if total <= 0.0:
                continue
            posterior[k] /= total  # eq. (2)
            parent[k], prob[k], next_state[k], observation[k] = i, total * folded, nxt, z  # eq. (1)
            k += 1
    return parent[:k], prob[:k], next_state[:k], observation[:k], posterior[:k]


@njit(cache=True)
def _animal_cell_after(sub, axis, n_rows, n_cols, k):
    """The cell of an animal in sub-state ``sub`` walking along ``axis`` after ``k`` more steps.

    On a line of ``n`` cells a walker that turns at the ends has phase ``u = x`` heading
    forward, ``2 (n - 1) - x`` heading back, and advances ``u`` by one per step mod ``2 (n - 1)``.
    """
    cell, heading = sub // 2, sub % 2
    row, col = cell // n_cols, cell % n_cols
    n, x = (n_rows, row) if axis == 0 else (n_cols, col)
    if n > 1:
        period = 2 * (n - 1)
        u = (x if heading == 0 else period - x) + k
        u %= period
        x = u if u <= n - 1 else period - u
    return x * n_cols + col if axis == 0 else row * n_cols + x


@njit(cache=True)
def _intercept(uav, sub, axis, n_rows, n_cols, delay):
    """``(k, cell)``: the first ``k >= 1`` such that the animal's cell ``delay + k`` steps on lies
    within ``k`` moves (Manhattan) of ``uav``."""
    ur, uc = uav // n_cols, uav % n_cols
    limit = n_rows + n_cols  # every cell is within n_rows + n_cols - 2 moves
    k = 1
    while True:
        cell = _animal_cell_after(sub, axis, n_rows, n_cols, delay + k)
        gap = abs(cell // n_cols - ur) + abs(cell % n_cols - uc) - k
        if gap <= 0 or k >= limit:
            return k, cell
        k += (gap + 1) // 2  # distance minus k falls by at most 2 per step: no earlier k can meet it


@njit(cache=True)
def _distance_field(target, uav_next, field, queue):
    """``field[c]``: the UAV's moves from ``c`` to ``target`` over free cells (-1: unreachable),
    by breadth-first search; ``target`` may be an obstacle (an animal over a rock): it is then
    the neighbours that get 1."""
    field[:] = -1
    field[target] = 0
    queue[0] = target
    head, tail = 0, 1
    while head < tail:
        here = queue[head]
        head += 1
        for a in range(4):
            there = uav_next[here, a]  # a free neighbour (a blocked cell's table points out of it too)
            if field[there] < 0:
                field[there] = field[here] + 1
                queue[tail] = there
                tail += 1


@njit(cache=True)
def _field_row(target, uav_next, fields, queue, row_of, owner, cursor):
    """The row of ``fields`` that holds the distance field of ``target``.

    ``fields`` caches the fields of the last ``len(owner)`` targets (a field depends on the
    target and the map alone, so the cache changes no move, only how often one is computed):
    ``row_of[cell]`` is the row of ``cell``'s field (-1: none), ``owner[row]`` the target a row
    holds.  On a miss the row ``cursor[0]`` is taken in turn (round robin) and recomputed."""
    row = row_of[target]
    if row >= 0:
        return row
    row = cursor[0]
    cursor[0] = (row + 1) % len(owner)
    if owner[row] >= 0:
        row_of[owner[row]] = -1
    owner[row], row_of[target] = target, row
    _distance_field(target, uav_next, fields[row], queue)
    return row


@njit(cache=True)
def _navigate(uav, target, u, uav_next, n_cols, fields, queue, row_of, owner, cursor):
    """The move towards ``target``: near it (Manhattan <= 2) or out of its reach, :func:`_move_towards`;
    else down the breadth-first distance field of ``target`` (cached by :func:`_field_row`),
    random among equally short moves."""
    gap = abs(target // n_cols - uav // n_cols) + abs(target % n_cols - uav % n_cols)
    if gap > 2:
        field = fields[_field_row(target, uav_next, fields, queue, row_of, owner, cursor)]
        if field[uav] > 0:
            best, ties, pick = field[uav], 0, -1
            for a in range(4):
                there = uav_next[uav, a]
                if there != uav and 0 <= field[there] < best:
                    best, ties, pick = field[there], 1, a
                elif there != uav and field[there] == best and pick >= 0:
                    ties += 1
                    if u * ties < 1.0:  # each of the equally short moves with probability 1 / ties
                        pick = a
            if pick >= 0:
                return pick
    return _move_towards(uav, target, u, uav_next, n_cols)


@njit(cache=True)
def _move_towards(uav, target, u, uav_next, n_cols):
    """A move of :data:`~activeclass_ros.domains.grid.MOVES` that shortens the Manhattan distance
    from ``uav`` to ``target`` and is open (``u`` picks among two); else a random open move."""
    dr, dc = target // n_cols - uav // n_cols, target % n_cols - uav % n_cols
    first, second = -1, -1  # the open shortening moves
    for a in range(4):  # north, east, south, west
        shortens = dr < 0 if a == 0 else (dc > 0 if a == 1 else (dr > 0 if a == 2 else dc < 0))
        if shortens and uav_next[uav, a] != uav:
            if first < 0:
                first = a
            else:
                second = a
    if first >= 0:
        return second if second >= 0 and u < 0.5 else first
    n_open = 0
    for a in range(4):
        n_open += uav_next[uav, a] != uav
    pick = int(u * n_open)
    for a in range(4):
        if uav_next[uav, a] != uav:
            if pick == 0:
                return a
            pick -= 1
    return 0  # boxed in: every move stays


@njit(cache=True)
def _default_action(state, belief, u, n_cells, uav_next, n_rows, n_cols, axes, relevant, settled, fields, queue,
                    row_of, owner, cursor):
    """:meth:`WildlifeProblem.default_action`: intercept the unsettled relevant animal (marginal
    confidence below ``settled``) that comes first in the quicker visiting order (both
    unsettled: ``k_1 + k_2`` of either order), or the least certain relevant one if none is."""
    uav, rest = state % n_cells, state // n_cells
    subs = (rest % (2 * n_cells), rest // (2 * n_cells))
    unsettled, least, least_j = 0, 2.0, 0
    open_j = -1
    for j in range(2):
        if not relevant[j]:
            continue
        kangaroo = belief[0] + belief[1] if j == 0 else belief[0] + belief[2]  # models m = 2 t_1 + t_2
        confidence = max(kangaroo, 1.0 - kangaroo)
        if confidence < least:
            least, least_j = confidence, j
        if confidence < settled:
            unsettled += 1
            open_j = j
    if unsettled == 2:  # the order that meets both sooner
        k1, cell1 = _intercept(uav, subs[0], axes[0], n_rows, n_cols, 0)
        k2, cell2 = _intercept(uav, subs[1], axes[1], n_rows, n_cols, 0)
        then2, _ = _intercept(cell1, subs[1], axes[1], n_rows, n_cols, k1)
        then1, _ = _intercept(cell2, subs[0], axes[0], n_rows, n_cols, k2)
        target = cell1 if k1 + then2 <= k2 + then1 else cell2
    else:
        j = open_j if unsettled == 1 else least_j
        target = _intercept(uav, subs[j], axes[j], n_rows, n_cols, 0)[1]
    return _navigate(uav, target, u, uav_next, n_cols, fields, queue, row_of, owner, cursor)


@njit(cache=True)
def _rollout(state, belief, cost, step, uniforms, horizon, cost_limit, goal_matrix, goal_floor, n_cells, uav_next,
             animal_next, n_cols, reach, offset_accuracy, between, between_valid, blocked, n_rows, policy_cols, axes,
             relevant, settled, fields, queue, row_of, owner, cursor):
    """:meth:`WildlifeProblem.rollout`: four uniforms per step (tie-break, model, o_1, o_2);
    returns ``(1 or 0, steps taken)``."""
    b = belief.copy()
    u, taken = 0, 0
    while True:
        for g in range(goal_matrix.shape[0]):
            mass = 0.0
            for m in range(4):
                mass += goal_matrix[g, m] * b[m]
            if mass >= goal_floor[g]:
                return 1.0, taken
        if step >= horizon or cost + 1.0 > cost_limit:
            return 0.0, taken
        action = _default_action(state, b, uniforms[u], n_cells, uav_next, n_rows, policy_cols, axes, relevant,
                                 settled, fields, queue, row_of, owner, cursor)
        state, uav, c1, c2 = _step(state, action, n_cells, uav_next, animal_next)
        p1 = _pair_accuracy(uav, c1, n_cols, reach, offset_accuracy, between, between_valid, blocked)
        p2 = _pair_accuracy(uav, c2, n_cols, reach, offset_accuracy, between, between_valid, blocked)
        model, mass = 3, 0.0  # the model from b, then its observation: a draw from eq. (1)
        for m in range(3):
            mass += b[m]
            if uniforms[u + 1] < mass:
                model = m
                break
        o1 = (model >> 1) if uniforms[u + 2] < p1 else 1 - (model >> 1)
        o2 = (model & 1) if uniforms[u + 3] < p2 else 1 - (model & 1)
        b /= _weights(b, p1, p2, 2 * o1 + o2, b)  # eq. (2)
        step += 1
        taken += 1
        cost += 1.0
        u += 4
