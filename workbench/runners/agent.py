"""The decision-time agent of the method: K candidate chunks, critic selection, chunk execution.

How a chunk is executed (the paper: "the chunk with the highest predicted value is selected for
execution"; its appendix, which we do not have, fixes the rest, so this is our documented choice):

* At a decision the agent builds the context of the last C observations (the current one and
  C-1 before it; at episode start the missing ones repeat the reset observation, exactly like
  :func:`workbench.data.samples.context_window` pads training samples), draws K chunks of H
  actions from the policy in **one batched** ``policy.sample`` call, and lets the critic pick
  one through :func:`workbench.models.planning.select_candidate`.
* The chosen chunk's first ``execute_horizon`` actions (default: all H) are then executed **in
  order**, one per :meth:`ChunkAgent.act` call, open loop; the next decision happens when they
  are used up. ``execute_horizon = H`` matches the critic's training samples, whose next context
  ``s_{n+}`` ends H steps after the decision.

Observations: :meth:`ChunkAgent.act` must be given the observation the env returned last (the
reset one first). Steps whose observation can never enter a decision context may be passed as
``None`` (the rollout then skips rendering the depth cameras for them);
:meth:`ChunkAgent.needs_observation` says whether the *next* observation will be needed.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from workbench.models.planning import SELECTORS, select_candidate
from workbench.obs_spec import obs_to_numpy
from workbench.presets import NUM_CANDIDATES

#: How far below its MC-dropout mean a candidate's value is taken when the critic ranks the K
#: candidates, in standard deviations (see :func:`workbench.models.planning.select_candidate`;
#: 0: the paper's argmax of the deterministic Q). 3: the best rule with the critic refit on the
#: agent's own rollouts, on a development block
#: (evidence: docs/findings.md, "The critic overrides the policy only behind a gate";
#: results/cpu/critic/README.md).
DEFAULT_PESSIMISM = 3.0


@dataclass
class Decision:
    """One decision: the context it saw, the K candidates, their critic scores and the pick."""

    context: dict[str, np.ndarray]
    """Observation context, each key (C, ...) float32 (oldest frame first)."""
    candidates: np.ndarray
    """(K, H, 10) raw actions in [-1, 1]."""
    scores: np.ndarray | None
    """(K,) critic score of each candidate (what the pick ranks: Q, or its lower bound with
    ``pessimism``; Q for random/single), or None without a critic."""
    chosen: int
    """Index of the executed candidate."""
    selector: str
    """The rule that picked it (uncertainty | softmax | random | single | max)."""
    threshold: float | None = None
    """The score a candidate had to exceed to override candidate 0, the policy's own sample
    (:func:`workbench.models.planning.select_candidate`); None without a critic choosing."""

    @property
    def overrode(self) -> bool:
        """Whether the critic executed another candidate than the policy's own sample."""
        return self.threshold is not None and self.chosen != 0

    @property
    def margin(self) -> float | None:
        """The best candidate's score minus :attr:`threshold`: > 0 where the critic overrode the
        policy's sample (by this much), <= 0 where the sample stood (the best fell this short)."""
        if self.threshold is None or self.scores is None:
            return None
        return float(np.max(self.scores) - self.threshold)

    @property
    def chunk(self) -> np.ndarray:
        """The chosen chunk (H, 10)."""
        return self.candidates[self.chosen]


class ChunkAgent:
    """Flow-matching policy + critic acting in an env, one action per :meth:`act` call.

    ``selector``: ``uncertainty``/``softmax``/``max`` pick the highest critic Q (the first two
    also check the critic's training aggregation), ``random`` a uniform pick, ``single``
    candidate 0 (use it with ``num_candidates=1``: the policy alone). ``seed`` seeds the
    policy's noise, the random pick and the critic's dropout masks, so an episode is
    reproducible. ``pessimism`` p: the critic ranks mean - p x std of its MC-dropout Q and
    overrides candidate 0 (the policy's own sample) only where that lower bound clears candidate
    0's mean + p x std (0: the argmax of its deterministic Q; see
    :func:`workbench.models.planning.select_candidate`).
    """

    def __init__(
        self,
        policy,
        critic=None,
        selector: str = "uncertainty",
        num_candidates: int = NUM_CANDIDATES,
        execute_horizon: int | None = None,
        seed: int = 0,
        device: str | torch.device = "cpu",
        integration_steps: int | None = None,
        pessimism: float = DEFAULT_PESSIMISM,
    ):
        self.set_selector(selector, critic)
        self.set_num_candidates(num_candidates)
        self.policy = policy
        self.context = int(policy.config.context)
        self.horizon = int(policy.config.horizon)
        self.set_execute_horizon(execute_horizon)
        self.device = torch.device(device)
        self.integration_steps = integration_steps
        if not pessimism >= 0:
            raise ValueError(f"pessimism must be >= 0, got {pessimism}")
        self.pessimism = float(pessimism)
        self.seed = int(seed)
        self.generator = torch.Generator(device=self.device)
        self.generator.manual_seed(self.seed)
        self._buffer: deque = deque(maxlen=self.context)
        self._queue: deque = deque()
        self._first = False
        self.last_decision: Decision | None = None
        self.num_decisions = 0
        self.step = 0

    # ------------------------------------------------------------------ episode
    def reset(self, obs: dict[str, Any], seed: int | None = None) -> None:
        """Start an episode at the reset observation ``obs`` (fills the context with C copies,
        the training padding). ``seed`` re-seeds the agent's random draws."""
        if seed is not None:
            self.seed = int(seed)
        self.generator.manual_seed(self.seed)
        first = obs_to_numpy(obs)
        self._buffer = deque([first] * self.context, maxlen=self.context)
        self._queue.clear()
        self._first = True
        self.last_decision = None
        self.num_decisions = 0
        self.step = 0

    def context_frames(self) -> list:
        """The frames of the current context, oldest first (what :meth:`start_from` takes)."""
        return list(self._buffer)

    def start_from(self, frames: list, chunk: np.ndarray) -> None:
        """Continue an episode from a saved context (``frames`` of :meth:`context_frames`, taken at
        a decision) with ``chunk``'s first ``execute_horizon`` actions queued: a branch
        (workbench/runners/branches.py). The observations after each action follow as in an
        episode (:meth:`observe`, then :meth:`pop_action`)."""
        if len(frames) != self.context:
            raise ValueError(f"start_from: {len(frames)} frames, the policy's context is {self.context}")
        self.generator.manual_seed(self.seed)
        self._buffer = deque(frames, maxlen=self.context)
        self._queue = deque(np.asarray(a, np.float32) for a in np.asarray(chunk)[: self.execute_horizon])
        self._first = False
        self.last_decision = None
        self.num_decisions = 0
        self.step = 0

    def needs_observation(self) -> bool:
        """Whether the observation after the action :meth:`act` just returned will be part of a
        decision context (it will be when the next decision is at most C-1 steps later)."""
        return len(self._queue) <= self.context - 1

    def act(self, obs: dict[str, Any] | None) -> np.ndarray:
        """The next action (10,) for the current observation ``obs`` (the one the env returned
        last; ``None`` for a step the agent said it does not need): :meth:`observe`, then
        :meth:`decide_if_needed`, then :meth:`pop_action`. A driver that shows each decision
        before it runs (the page) calls the three itself, in this order."""
        self.observe(obs)
        self.decide_if_needed()
        return self.pop_action()

    def observe(self, obs: dict[str, Any] | None) -> None:
        """Take the observation the env returned after the last action (the reset one was taken
        by :meth:`reset`, so the first call after it only marks that)."""
        if not self._buffer:
            raise RuntimeError("ChunkAgent.observe before reset(obs)")
        if self._first:
            self._first = False  # obs is the reset observation already in the buffer
        else:
            self._buffer.append(None if obs is None else obs_to_numpy(obs))

    def decide_if_needed(self) -> Decision | None:
        """With the chosen chunk used up, make the next decision and queue it; returns it (None
        while actions of the current chunk are left)."""
        if self._queue:
            return None
        self.queue(self.decide())
        return self.last_decision

    def pop_action(self) -> np.ndarray:
        """The next queued action of the chosen chunk (decides first if none is left)."""
        if not self._buffer:
            raise RuntimeError("ChunkAgent.pop_action before reset(obs)")
        if self._first:  # the reset observation is taken: nothing more will come before this action
            self._first = False
        self.decide_if_needed()
        self.step += 1
        return self._queue.popleft()

    def queue(self, decision: Decision, replaces_last: bool = False) -> None:
        """Execute ``decision``: its chosen chunk's first ``execute_horizon`` actions, in order.
        ``replaces_last``: the same candidates picked again (a selector toggle before any of the
        last decision's actions ran), not a new decision."""
        self._queue = deque(np.asarray(a, np.float32) for a in decision.chunk[: self.execute_horizon])
        self.last_decision = decision
        self.num_decisions += 0 if replaces_last else 1

    @property
    def actions_left(self) -> int:
        """Actions of the chosen chunk still to execute before the next decision."""
        return len(self._queue)

    def set_selector(self, selector: str, critic=None) -> None:
        """Pick the following decisions' candidates with ``selector`` (and ``critic``, which the
        critic selectors need); the queued chunk is left alone."""
        if selector not in SELECTORS:
            raise ValueError(f"selector must be one of {SELECTORS}, got {selector!r}")
        if critic is None and selector not in ("random", "single"):
            raise ValueError(f"selector {selector!r} needs a critic")
        self.selector, self.critic = selector, critic

    def set_execute_horizon(self, n: int | None) -> None:
        """Actions of each following chosen chunk to execute (None: all H)."""
        n = self.horizon if n is None else int(n)
        if not 1 <= n <= self.horizon:
            raise ValueError(f"execute_horizon must be in [1, H={self.horizon}], got {n}")
        self.execute_horizon = n

    def set_num_candidates(self, k: int) -> None:
        """K for the following decisions."""
        if int(k) < 1:
            raise ValueError(f"num_candidates must be >= 1, got {k}")
        self.num_candidates = int(k)

    # ------------------------------------------------------------------ decisions
    def current_context(self) -> dict[str, np.ndarray]:
        frames = list(self._buffer)
        if any(f is None for f in frames):
            raise RuntimeError("decision context contains a skipped observation (act(None) at a needed step)")
        return {k: np.stack([f[k] for f in frames]) for k in frames[-1]}

    def _torch_context(self, context: dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
        return {k: torch.as_tensor(v, dtype=torch.float32, device=self.device).unsqueeze(0) for k, v in context.items()}

    def decide(self, context: dict[str, np.ndarray] | None = None) -> Decision:
        """Sample K candidates for ``context`` (default: the agent's current one) in one batched
        policy call and select one; does not change what the agent executes (see :meth:`queue`)."""
        context = self.current_context() if context is None else context
        obs = self._torch_context(context)
        kwargs = {} if self.integration_steps is None else {"steps": self.integration_steps}
        candidates = self.policy.sample(obs, num_samples=self.num_candidates, generator=self.generator, **kwargs)
        return self._select(context, obs, candidates, self.selector)

    def rescore(self, decision: Decision, selector: str) -> Decision:
        """The same candidates picked by another selector (the UI's toggle)."""
        obs = self._torch_context(decision.context)
        cand = torch.as_tensor(decision.candidates, dtype=torch.float32, device=self.device).unsqueeze(0)
        return self._select(decision.context, obs, cand, selector)

    def _select(self, context, obs, candidates: torch.Tensor, selector: str) -> Decision:
        critic = self.critic  # with random/single the scores are still Q, for display
        index, scores, threshold = select_candidate(
            critic,
            obs,
            candidates,
            selector=selector,
            generator=self.generator,
            pessimism=self.pessimism,
            return_threshold=True,
        )
        threshold = float(threshold[0]) if critic is not None else float("nan")
        return Decision(
            context=context,
            candidates=candidates[0].detach().cpu().numpy().astype(np.float32),
            scores=None if critic is None else scores[0].detach().cpu().numpy().astype(np.float32),
            chosen=int(index[0]),
            selector=selector,
            threshold=None if np.isnan(threshold) else threshold,
        )


__all__ = ["DEFAULT_PESSIMISM", "ChunkAgent", "Decision", "obs_to_numpy"]
