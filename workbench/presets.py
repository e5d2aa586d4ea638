"""Every scale preset of the project, in one place: ``smoke``, ``cpu`` and ``paper`` mean the same
thing in every verb.

* ``smoke``: minutes on 2 CPU cores (tests, CI, ``make run``);
* ``cpu``: a few hours on 2 CPU cores, every long job resumable;
* ``paper``: a GPU, the paper's sizes.

One preset per stage of the data flow (collect -> train-policy -> train-critic -> rollouts ->
eval / experiment). A verb's flags override its preset field by field. What the values cost and
why they were chosen (the measurements behind them) is in ``docs/findings.md`` and
``docs/benchmarks.md``; this module holds data only, so every layer can import it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from workbench.vocabulary import MODES, TASKS

# ----------------------------------------------------------------------------- collect
#: the demos' DART bursts and expert variations, the same at every scale. ``perturb``: DART bursts
#: of this std on the experts' actions (clean demos teach a policy no recovery; docs/findings.md,
#: "DART bursts on the demonstrations" and "Approach offsets off by default").
DEMO_VARIATION: dict = dict(perturb=0.3, approach_offset=0.0, hold_turn_scale=0.15, carry_arm_scale=0.5)
#: scale -> CollectConfig values; the cpu policies read no images, so cpu collects state only.
COLLECT_PRESETS: dict[str, dict] = {
    "smoke": dict(per_mode=2, num_layouts=2, shard_size=1, depth=True, **DEMO_VARIATION),
    "cpu": dict(per_mode=100, num_layouts=50, shard_size=5, depth=False, **DEMO_VARIATION),
    "paper": dict(per_mode=6400, num_layouts=1000, shard_size=20, depth=True, **DEMO_VARIATION),
}


# ----------------------------------------------------------------------------- policy
#: scale -> (FlowPolicyConfig values, PolicyTrainConfig values) over the dataclass defaults. The
#: cpu model is as wide as the six modes need to be learned apart (docs/findings.md,
#: "Learned skills" and "The cpu policy's width"); its price is the K = 16 decision's latency
#: (docs/benchmarks.md, "Timings behind the presets and defaults").
POLICY_PRESETS: dict[str, tuple[dict, dict]] = {
    "smoke": (
        dict(d_model=64, num_heads=4, denoiser_layers=2, cnn_channels=(8, 16, 32)),
        dict(steps=300, batch_size=32, warmup_steps=30, ema_decay=0.99, checkpoint_every=100, log_every=10),
    ),
    "cpu": (
        dict(d_model=256, num_heads=8, denoiser_layers=2, ffn_mult=4),
        dict(steps=8000, batch_size=256, warmup_steps=500, checkpoint_every=1000, log_every=50),
    ),
    "paper": (
        dict(
            d_model=256, num_heads=8, condition_layers=2, denoiser_layers=6, ffn_mult=4, cnn_channels=(32, 64, 128, 128)
        ),
        dict(steps=200_000, batch_size=256, warmup_steps=2000, ema_decay=0.9995, checkpoint_every=5000, log_every=100),
    ),
}
#: scale -> the observation inputs its policies read by default (workbench.obs_spec.INPUT_SETS).
POLICY_INPUT_PRESETS: dict[str, str] = {"smoke": "state+scan+depth", "cpu": "state+scan", "paper": "state+scan+depth"}

# ----------------------------------------------------------------------------- critic
#: scale -> CriticConfig values; a flag given explicitly overrides its preset. The critic's depth
#: CNN is narrower than the policy's on CPU: it encodes every next context once per planning
#: iteration, and the task reward is mostly a function of the low-dim state.
CRITIC_PRESETS: dict[str, dict] = {
    "smoke": dict(
        iterations=2,
        epochs_per_iteration=2,
        num_candidates=8,
        mc_passes=8,
        hidden_dim=128,
        d_model=32,
        cnn_channels=(8, 16, 32, 32),
        stride=2,
        flow_steps=4,
        batch_size=128,
        value_batch_size=64,
    ),
    "cpu": dict(
        iterations=2,
        epochs_per_iteration=3,
        num_candidates=16,
        mc_passes=8,
        hidden_dim=128,
        d_model=64,
        cnn_channels=(8, 16, 32, 32),
        stride=4,
        flow_steps=None,
        batch_size=256,
        value_batch_size=128,
    ),
    "paper": dict(
        iterations=5,
        epochs_per_iteration=20,
        num_candidates=16,
        mc_passes=8,
        hidden_dim=512,
        d_model=128,
        cnn_channels=(16, 32, 64, 64),
        stride=1,
        flow_steps=None,
        batch_size=512,
        value_batch_size=1024,
    ),
}

# ----------------------------------------------------------------------------- step limits
#: Step limit of a behaviour-mode episode: the sub-task envs' registered limit (twice the experts').
MODE_MAX_STEPS = 1200
#: Episode step limits of smoke and cpu: ~1.3x the longest oracle-expert episode of 30 per task
#: (benchmarks/expert_success.py --n 30), so the oracle row is not cut short and a learner gets the
#: oracle's time and a margin. The paper's limit (5,000 Habitat steps) is the paper scale's.
STEP_LIMITS: dict[str, int] = {"nav-place": 900, "nav-pick-nav-place": 1800, "nav-open-pick-nav-place": 2700}
#: Five chained targets on Nav-Pick-Nav-Place: about 1,100 steps for the first, ~1,000 per extra.
CHAINED_STEP_LIMIT = 5000
#: The paper's step limit of every task episode.
PAPER_STEP_LIMIT = 5000
#: K: candidates sampled per decision (the paper's).
NUM_CANDIDATES = 16

# ----------------------------------------------------------------------------- rollouts
#: The envs the agent's own rollouts run in: the six sub-task envs, then the three tasks.
ROLLOUT_ENVS: tuple[str, ...] = MODES + TASKS
#: scale -> episodes per env, the envs, and a step limit (None: each env's own).
ROLLOUT_PRESETS: dict[str, dict] = {
    "smoke": dict(episodes=1, envs=("place", "nav-place"), max_steps=120),
    "cpu": dict(episodes=24, envs=ROLLOUT_ENVS, max_steps=None),
    "paper": dict(episodes=100, envs=ROLLOUT_ENVS, max_steps=None),
}


# ----------------------------------------------------------------------------- evaluation and tables
@dataclass
class ExperimentPreset:
    """What a table cell and its training get at one scale (``workbench experiment`` and, for the
    evaluation fields, ``workbench eval``: a cpu-scale eval cell is a cpu-scale table cell)."""

    seeds: int
    episodes: int
    max_steps: dict
    chained_max_steps: int
    bc_steps: int | None  # BC skill policy training steps (None: the train-policy preset) ...
    # ... unless bc_epochs is set: then each skill trains for that many epochs of its own demos
    # ("main": as many as the main policy made of the whole set), so a long mode gets its steps
    bc_epochs: float | str | None
    # epochs of each task-specific agent's policy on its own demos ("main": the main policy's;
    # None: the train-policy preset's steps, whatever the demos' size)
    task_specific_epochs: float | str | None
    st_steps: int  # Skill Transformer training steps, unless st_epochs is set ...
    # ... then epochs of its own task's full-task demos at its batch size ("main": the main policy's)
    st_epochs: float | str | None
    # full-task demos per task for the Skill Transformer (None: the collect preset); cpu: as many as
    # the sub-task demos of one mode (the paper: 10,000 per task against 6,400 per mode)
    full_task_per_task: int | None
    num_candidates: int = NUM_CANDIDATES
    eval_workers: int = 1  # processes per evaluation (workbench eval --workers)
    extra: dict = field(default_factory=dict)

    def step_limit(self, task: str, num_targets: int = 1) -> int:
        """The step limit of one episode of ``task`` (a task, or a behaviour mode in its sub-task env)."""
        if task in MODES:
            return MODE_MAX_STEPS
        return self.chained_max_steps if num_targets > 1 else self.max_steps[task]


#: scale -> the tables' preset. Statistics and why: docs/findings.md ("The paper's tables at cpu scale",
#: "Statistics at cpu scale"); cost: docs/benchmarks.md ("What each table costs on 2 cores").
EXPERIMENT_PRESETS: dict[str, ExperimentPreset] = {
    "smoke": ExperimentPreset(
        seeds=2,
        episodes=1,
        max_steps=dict(STEP_LIMITS),
        chained_max_steps=CHAINED_STEP_LIMIT,
        bc_steps=60,
        bc_epochs=None,
        task_specific_epochs=None,
        st_steps=60,
        st_epochs=None,
        full_task_per_task=2,
        num_candidates=4,
    ),
    "cpu": ExperimentPreset(
        seeds=1,
        episodes=50,
        max_steps=dict(STEP_LIMITS),
        chained_max_steps=CHAINED_STEP_LIMIT,
        bc_steps=None,
        bc_epochs="main",
        task_specific_epochs="main",
        st_steps=2000,
        st_epochs="main",
        full_task_per_task=100,
        eval_workers=2,
    ),
    "paper": ExperimentPreset(
        seeds=3,
        episodes=100,
        max_steps={t: PAPER_STEP_LIMIT for t in TASKS},
        chained_max_steps=PAPER_STEP_LIMIT,
        bc_steps=None,
        bc_epochs=None,
        task_specific_epochs=None,
        st_steps=50_000,
        st_epochs=None,
        full_task_per_task=None,
    ),
}


def check_scale(scale: str) -> None:
    """A one-line error for a scale no preset has."""
    if scale not in EXPERIMENT_PRESETS:
        raise ValueError(f"scale must be one of {tuple(EXPERIMENT_PRESETS)}, got {scale!r}")


__all__ = [
    "CHAINED_STEP_LIMIT",
    "COLLECT_PRESETS",
    "CRITIC_PRESETS",
    "EXPERIMENT_PRESETS",
    "ExperimentPreset",
    "MODE_MAX_STEPS",
    "NUM_CANDIDATES",
    "PAPER_STEP_LIMIT",
    "POLICY_INPUT_PRESETS",
    "POLICY_PRESETS",
    "ROLLOUT_ENVS",
    "ROLLOUT_PRESETS",
    "STEP_LIMITS",
    "check_scale",
]
