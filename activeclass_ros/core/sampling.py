"""What the sampling planners (CB-AMS, MCTS) share: budget, belief graph, seeded streams, ties.

Both sample the belief MDP from a cached :class:`~activeclass_ros.core.belief_graph.BeliefGraph`
with a seeded :class:`~activeclass_ros.core.kernels.UniformStream`; the Generators their
Python side needs (the tie-breaker's, MCTS's rollout hook's) are children of that stream's
seed sequence, so one seed fixes everything.  Equal root values are broken the same way in
both: the domain's ``default_action`` when it is among them, else a seeded random one
(``docs/planners.md``).
"""

from __future__ import annotations

import numpy as np

from .belief_graph import BeliefGraph
from .kernels import UniformStream
from .planner import Planner
from .problem import ClassificationProblem, Node


class SamplingPlanner(Planner):
    """Base of CB-AMS and MCTS: ``samples`` per decision, a ``time_limit``, UCB1's ``exploration``."""

    #: What one unit of ``samples`` is, for the error message (``"sample per stage"``...).
    sample_unit = "sample"

    def __init__(self, problem: ClassificationProblem, samples: int, seed: int | None, time_limit: float | None,
                 exploration: float):
        super().__init__(problem)
        if samples < 1:
            raise ValueError(f"{self.name} needs at least one {self.sample_unit}, got samples={samples}")
        self.samples = samples
        self.time_limit = time_limit
        self.exploration = exploration
        self.graph = BeliefGraph(problem)
        self._request = np.zeros(2, dtype=np.int64)  # the kernel's (node, action) pause request
        policy = getattr(problem, "default_action", None)
        self._default_policy = policy if callable(policy) else None
        self._seed(seed)

    def _seed(self, seed: int | None) -> None:
        """Restart the uniform stream at ``seed`` and the Generators derived from it."""
        self.uniforms = UniformStream(seed)
        self._derive_generators()

    def _derive_generators(self) -> None:
        """The tie-breaker's Generator (subclasses derive more, in a fixed order)."""
        self._tie_rng = self._derived_rng()

    def _derived_rng(self) -> np.random.Generator:
        """A Generator for the Python side: the next child of the uniform stream's seed sequence."""
        return np.random.default_rng(self.uniforms.rng.bit_generator.seed_seq.spawn(1)[0])

    def _default_or_random(self, node: Node, tied: np.ndarray) -> int | None:
        """The tie rule: one action of ``tied``, or ``None`` to let the caller narrow them first.

        A single action is the answer; among several, ``default_action`` when it is one of them;
        otherwise ``None``.
        """
        if len(tied) == 1:
            return int(tied[0])
        if self._default_policy is not None:
            fallback = int(self._default_policy(node, self._tie_rng))
            if fallback in tied:
                return fallback
        return None

    def _random_among(self, tied: np.ndarray) -> int:
        """A seeded random one of ``tied``."""
        return int(tied[0]) if len(tied) == 1 else int(self._tie_rng.choice(tied))
