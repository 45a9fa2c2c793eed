"""Monte Carlo tree search over the belief MDP (paper Algorithm 3), anytime, receding horizon.

One simulation from the root ``q0``:

* **Select** (Alg. 3 lines 8-10): at an in-tree node take an untried available action, else
  UCB1 ``Q(q,a)/N(q,a) + c sqrt(2 ln n / N(q,a))`` with ``n`` the visit count of the
  *parent* node ``q``; the chance node ``(q, a)`` then draws ``q'`` from eq. (1), with the
  posterior of eq. (2) and the cost of eq. (3).
* **Expand** (line 11): the first node reached that is not in the tree yet joins it.
* **Simulate** (line 12): a random rollout from that node -- uniformly random available
  actions -- until a terminal node: goal -> 1; unsafe, cost bound (no affordable action)
  or horizon reached -> 0.  A terminal node met during selection returns its value at once.
  When the problem has a ``rollout(node, rng)`` hook (see
  :class:`~activeclass_ros.core.problem.ClassificationProblem`), the kernel pauses with
  :data:`NEED_ROLLOUT` and the hook's return is the leaf's value: rollout nodes never join
  the graph.
* **Backpropagate** (lines 13-16): every ``(q, a)`` on the path gets ``N += 1`` and a new
  ``Q(q, a)`` (below).

The value of an action estimates ``P_max`` from its chance node, and the planner reports the
root's best action value.  Slips of the printed pseudocode, fixed here:

1. backpropagation reads ``Q <- gamma (R - Q)``, which is not an average of anything;
   it must be the incremental update ``Q <- Q + gamma (R - Q)``, and with
   ``gamma = 1 / N`` that is the running mean of the returns (``backup="mean"``);
2. ``Select`` uses ``ln n`` without defining ``n``: it is the parent's visit count;
3. ``Expand`` initialises ``Q(q) <- Q(parent)`` -- unnecessary with a running mean, whose
   first sample overwrites any prior, so new nodes start at ``N = 0``;
4. the next node of a chance node is drawn from eq. (1) with the belief of eq. (2)
   (the outer loop's ``q' ~ P(. | q, a)``, ``c <- C(q, a, q')``); online, the true
   system supplies it and the search restarts from the reached node.

Beyond the pseudocode (measured in ``docs/planners.md``):

* **Backup.** The chance node's distribution is enumerated (and cached), so the default
  ``backup="bellman"`` sets ``Q(q,a) = sum_k p_k V(q'_k) / sum_k p_k`` over the children
  already valued (terminal, or visited), with ``V(q) = max_a Q(q, a)`` once ``q`` is
  expanded and its rollout return before -- the partial Bellman backup of DP-UCT (Keller and
  Helmert, ICAPS 2013), the DP of Section 4.1 on the explored graph.  The running mean of
  returns cannot separate actions whose values differ by 0.01 within 1000 simulations.
* **Rollout.** Each rollout step collects the probability of landing in ``G`` and goes on
  into an open child drawn with probability ``p_k / P(open)``; the return, the accumulated
  goal probability, has the expectation of the paper's 0/1 rollout and less variance.
  With the problem's ``rollout`` hook the leaf's value is the hook's 0/1 return instead
  (its Generator spawned from the planner's seed), and enumerations serve tree nodes only.
* **Transpositions.** Statistics live on the nodes of a
  :class:`~activeclass_ros.core.belief_graph.BeliefGraph`: equal belief nodes share ``N``
  and ``Q``, which is sound because the value of ``(s, b, e, k)`` does not depend on the
  path to it.  Between decisions the statistics are kept -- the subtree of the reached node
  is reused -- and so are they across episodes (:meth:`MCTSPlanner.reset`), because
  ``N``, ``Q`` and ``V`` of a belief node are statistics of the belief MDP, which does not
  depend on the episode's true model: the first decision of a new episode starts warm.
  ``keep_statistics=False`` drops them at every reset (each episode searches from scratch).
  The graph itself is kept either way, being a function of the problem; when
  :meth:`~activeclass_ros.core.belief_graph.BeliefGraph.trim` clears it, the statistics go too.

Anytime: a decision stops after ``samples`` simulations or at the deadline, whichever comes
first (at least one simulation runs), and returns the best action found so far -- the
argmax of ``Q(q0, a)`` (Alg. 3 line 18).  Ties go, in turn, to the problem's
``default_action`` when it is among them (the fallback when the search has no signal), to
the action whose successful hooked rollouts reached ``G`` in fewer steps on average (classify
sooner: the slack is kept), and to a random one drawn from the planner's seeded stream.  Without the rollout
hook values tie when they are equal (e.g. all 0 when no rollout reaches ``G``); with it the
returns are 0/1, so an action ties with the best when their difference is within
:data:`TIE_SIGMAS` binomial standard errors ``sqrt(Q (1 - Q) / N)`` of the two -- at 50 ms a
decision on a 100 x 100 grid runs about 140 rollouts, whose noise (a few points) would
otherwise pick among nearly equal actions at random and waste the slack.
"""

from __future__ import annotations

import time

import numpy as np

from .belief_graph import PREFETCH_WINDOW, UNAVAILABLE, resized
from .kernels import DONE, NEED_EXPANSION, NEED_RANDOM, plain
from .mcts_kernel import FINISHED, NEED_ROLLOUT, RETURN, SELECT, SearchSettings, SearchState, search_kernel
from .planner import PlanResult
from .problem import ClassificationProblem, Node
from .sampling import SamplingPlanner
from .solvers import BACKUPS

#: With 0/1 rollout returns, root actions whose values differ by at most this many standard
#: errors of the difference tie (and go to the sooner goal, then the default policy).
TIE_SIGMAS = 1.0

#: Longest stretch of simulations between two looks at the clock, in seconds.
_CLOCK_INTERVAL = 0.002
#: Under a deadline: simulations of the first kernel call of a decision, and the most the
#: next call's count may grow over the last one's while it is aimed at the clock interval.
_FIRST_CHUNK, _CHUNK_GROWTH = 16, 4
#: Shortest kernel call time credited when estimating the simulation rate (seconds).
_MIN_TIMED = 1e-6


class MCTSPlanner(SamplingPlanner):
    """Algorithm 3 with the fixes above; ``samples`` simulations per decision.

    ``backup="bellman"`` (default) or ``"mean"`` (the running mean of returns), and the UCB1
    ``exploration`` constant (1: the paper's ``sqrt(2 ln n / N)``); ``keep_statistics`` (default
    true) keeps the node statistics from one episode to the next.
    """

    name = "mcts"
    sample_unit = "simulation per decision"

    def __init__(self, problem: ClassificationProblem, samples: int = 1000, seed: int | None = 0,
                 time_limit: float | None = None, exploration: float = 1.0, backup: str = "bellman",
                 keep_statistics: bool = True):
        if backup not in BACKUPS:
            raise ValueError(f"unknown MCTS backup {backup!r} (choose from {', '.join(BACKUPS)})")
        self.backup = backup
        self.keep_statistics = keep_statistics
        self.visits = None  # the statistics, made by the first reset
        hook = getattr(problem, "rollout", None)
        self._rollout_hook = hook if callable(hook) else None
        super().__init__(problem, samples, seed, time_limit, exploration)
        self._path_node = np.zeros(problem.horizon + 1, dtype=np.int64)
        self._path_action = np.zeros(problem.horizon + 1, dtype=np.int64)
        self._rollout = np.zeros(2)
        self._goal_steps = np.zeros(problem.n_actions)  # per root action, this decision: steps to G of
        self._goal_rollouts = np.zeros(problem.n_actions, dtype=np.int64)  # the hooked rollouts that reached it
        self.reset()
        self._run_kernel(*self._decision_records(self._progress()), 0)  # compile (or load) the kernel now, not in a timed decision

    def _derive_generators(self) -> None:
        """The rollout hook's Generator, then the tie-breaker's (children of the uniform stream's seed)."""
        self._rollout_rng = self._derived_rng()
        super()._derive_generators()

    def reset(self, seed: int | None = None) -> None:
        """New episode: keep the graph, and the statistics unless ``keep_statistics`` is false or
        the graph was cleared; reseed when ``seed`` is given."""
        if seed is not None:
            self._seed(seed)
        nodes = self.graph.n_nodes
        self.graph.trim()
        if self.keep_statistics and self.visits is not None and self.graph.n_nodes == nodes:
            return
        n, a = self.graph.capacity, self.problem.n_actions
        self.visits = np.zeros(n, dtype=np.int64)  # n(q): passes through q, its expansion included
        self.count = np.zeros((n, a), dtype=np.int64)  # N(q, a)
        self.total = np.zeros((n, a))  # N(q, a) Q(q, a)
        self.value = np.zeros(n)  # V(q): rollout return of a leaf, max_a Q(q, a) once expanded (bellman)

    def _plan(self, node: Node, deadline: float | None) -> PlanResult:
        if deadline is None and self.time_limit is not None:
            deadline = time.perf_counter() + self.time_limit
        root = self.graph.node_id(node)
        self._goal_steps[:], self._goal_rollouts[:] = 0.0, 0
        finished = self._simulate(root, deadline)
        return self._answer(node, root, finished)

    def _simulate(self, root: int, deadline: float | None) -> int:
        """Run up to ``samples`` simulations from ``root`` before ``deadline``; returns how many."""
        progress = self._progress()
        state, settings = self._decision_records(progress)
        self._path_node[0] = root
        chunk = _FIRST_CHUNK
        while progress[FINISHED] < self.samples:
            target = self.samples if deadline is None else min(self.samples, progress[FINISHED] + chunk)
            started, before = time.perf_counter(), progress[FINISHED]
            code = self._run_kernel(state, settings, target)
            if code == NEED_EXPANSION:
                self._expand(int(self._request[0]), int(self._request[1]))
            elif code == NEED_RANDOM:
                self.uniforms.refill()
            elif code == NEED_ROLLOUT:
                leaf = self._leaf_node(int(self._request[0]))
                reward, steps = self._rollout_hook(leaf, self._rollout_rng)
                self._rollout[RETURN] = float(reward)
                if reward > 0.0:  # the goal after this many steps from the root, under its first action
                    first = self._path_action[0]
                    self._goal_steps[first] += leaf.step + steps - self.graph.step[root]
                    self._goal_rollouts[first] += 1
            if deadline is not None:
                now = time.perf_counter()
                if now >= deadline and progress[FINISHED] > 0:
                    break
                if code == DONE:  # aim the next chunk at the clock interval
                    rate = (progress[FINISHED] - before) / max(now - started, _MIN_TIMED)
                    chunk = int(max(1, min(rate * min(_CLOCK_INTERVAL, deadline - now), _CHUNK_GROWTH * chunk)))
        return int(progress[FINISHED])

    @staticmethod
    def _progress() -> np.ndarray:
        """A fresh simulation position: selecting from the root, no simulation finished."""
        return np.array([SELECT, 0, -1, -1, 0], dtype=np.int64)

    def _expand(self, g: int, a: int) -> None:
        """Enumerate ``(g, a)``.  With the rollout hook only tree nodes are ever enumerated, so
        the batch is the most recent tree nodes (``visits > 0``) that still lack ``a``."""
        if self._rollout_hook is None:
            self.graph.expand(g, a)
            return
        n = self.graph.n_nodes
        lo = max(0, n - PREFETCH_WINDOW)
        tree = lo + np.flatnonzero(self.visits[lo:n] > 0)
        self.graph.expand(g, a, tree[::-1])

    def _leaf_node(self, g: int) -> Node:
        graph = self.graph
        return Node(int(graph.state[g]), graph.belief[g].copy(), float(graph.cost[g]), int(graph.step[g]))

    def _decision_records(self, progress: np.ndarray) -> tuple[tuple, tuple]:
        """The kernel's :class:`SearchState` and :class:`SearchSettings` for one decision (plain tuples)."""
        state = SearchState(self._path_node, self._path_action, progress, self._rollout, self._request)
        settings = SearchSettings(float(self.exploration), self.backup == "bellman", self._rollout_hook is not None)
        return plain(state), plain(settings)

    def _run_kernel(self, state: tuple, settings: tuple, target: int) -> int:
        n = self.graph.capacity  # the graph may have grown: grow the statistics with it
        self.visits, self.count, self.total, self.value = (
            resized(x, n, 0) for x in (self.visits, self.count, self.total, self.value))
        stats = (self.visits, self.count, self.total, self.value)  # TreeStats (a plain tuple: built every call)
        return search_kernel(self.graph.kernel_arrays(), stats, state, self.uniforms.arrays, settings, target)

    def _answer(self, node: Node, root: int, finished: int) -> PlanResult:
        """The best action so far: argmax of ``Q(q0, a)``, ties broken by :meth:`_break_tie`."""
        count, total = self.count[root], self.total[root]
        tried = np.flatnonzero(count > 0)
        means = total[tried] / count[tried]
        top = int(np.argmax(means))
        tolerance = 0.0
        if self._rollout_hook is not None:  # 0/1 returns: binomial noise of each mean
            noise = means * (1.0 - means) / count[tried]
            tolerance = TIE_SIGMAS * np.sqrt(noise[top] + noise)
        best = self._break_tie(node, tried[means >= means[top] - tolerance])
        available = self.graph.first_edge[root] != UNAVAILABLE
        stats = {
            "backup": self.backup,
            "action_values": [float(total[a] / count[a]) if count[a] else None for a in range(len(count))],
            "action_visits": [int(c) if ok else None for c, ok in zip(count, available)],
            "root_visits": int(self.visits[root]),
            "graph_nodes": self.graph.n_nodes,
        }
        return PlanResult(best, float(total[best] / count[best]), finished, stats=stats)

    def _break_tie(self, node: Node, tied: np.ndarray) -> int:
        """One of the equally valued root actions ``tied``: ``default_action`` if among them,
        else the fewest mean steps to ``G`` over this decision's successful hooked rollouts,
        else a random one."""
        chosen = self._default_or_random(node, tied)
        if chosen is not None:
            return chosen
        if self._goal_rollouts[tied].any():
            reached = self._goal_rollouts[tied]
            steps = np.where(reached > 0, self._goal_steps[tied] / np.maximum(reached, 1), np.inf)
            tied = tied[steps == steps.min()]
        return self._random_among(tied)
