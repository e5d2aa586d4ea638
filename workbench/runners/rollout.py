"""Run one episode of a task env with an *actor* and return its record.

An actor is anything with the small :class:`Actor` protocol: the method's
:class:`~workbench.runners.agent.ChunkAgent` (wrapped by :class:`AgentActor`), an oracle plan
executing scripted experts or BC skills (:mod:`workbench.runners.oracle`), or the
Skill-Transformer baseline (:mod:`workbench.models.baselines.skill_transformer`).

Step limit: ``max_steps`` (default :data:`DEFAULT_MAX_STEPS` = 5,000 control steps, the paper's
episode limit) ends an episode unsuccessfully; success ends it at once (the env terminates).

Rendering: on the CPU the depth cameras cost many times what physics does (docs/benchmarks.md,
"Timings behind the presets and defaults"). An
actor that reads depth only at some steps says so through ``needs_observation()``; the rollout
then turns the env's depth rendering off for the other steps (the state keys still come every
step). The chunk agent reads the C observations before each decision, so with C=2 and H=8 it
renders 2 of every 8 steps; what it sees at those steps is exactly what an always-rendering
env would show (rendering does not touch the physics). With ``video`` every step is rendered.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np

from workbench.presets import PAPER_STEP_LIMIT
from workbench.runners.agent import ChunkAgent

#: The paper's episode limit in control steps (20 Hz), also the envs' registered limit.
DEFAULT_MAX_STEPS = PAPER_STEP_LIMIT


class Actor(Protocol):
    """What :func:`run_episode` drives."""

    name: str
    stochastic: bool  # whether the seed changes its behaviour (deterministic actors need one seed)
    needs_depth: bool  # whether it reads depth images at all

    def reset(self, env, obs: dict, seed: int) -> None: ...

    def act(self, env, obs: dict | None) -> np.ndarray: ...

    def needs_observation(self) -> bool: ...

    def failure_reason(self, env) -> str | None: ...

    def summary(self) -> dict: ...

    # optional: ``gave_up() -> bool`` ends the episode early (an oracle plan whose skill failed)


class AgentActor:
    """The method (or an ablation): a :class:`ChunkAgent` as an actor."""

    def __init__(self, agent: ChunkAgent, name: str = "ours"):
        self.agent = agent
        self.name = name
        # a state-only policy (and critic) runs in a state env: nothing is rendered
        critic_depth = getattr(getattr(agent.critic, "config", None), "depth_keys", ())
        self.needs_depth = bool(agent.policy.config.depth_keys) or bool(critic_depth)
        # with one candidate and no critic, the only randomness is the policy noise: still stochastic
        self.stochastic = True

    def reset(self, env, obs, seed):
        self.agent.reset(obs, seed=seed)

    def act(self, env, obs):
        return self.agent.act(obs)

    def needs_observation(self) -> bool:
        return self.agent.needs_observation()

    def failure_reason(self, env) -> str | None:
        return None

    def summary(self) -> dict:
        return {
            "decisions": self.agent.num_decisions,
            "num_candidates": self.agent.num_candidates,
            "execute_horizon": self.agent.execute_horizon,
            "selector": self.agent.selector,
        }


@dataclass
class EpisodeRecord:
    """What one episode produced (written as JSON per episode; schema in :mod:`workbench.runners.evaluation`)."""

    task: str
    method: str
    seed: int
    episode_index: int
    layout_seed: int
    episode_seed: int
    num_targets: int
    max_steps: int
    steps: int
    success: bool
    targets_done: int
    failure_reason: str | None
    wall_s: float
    rendered_steps: int
    actor: dict = field(default_factory=dict)
    video: str | None = None
    end_state: dict = field(default_factory=dict)
    """Where the episode left the world: ``base_pose`` (x, y, yaw) and ``object`` (x, y, z), so a
    replay (the page's episode browser) can be checked against it."""

    def to_json(self) -> dict:
        return asdict(self)

    @classmethod
    def from_json(cls, d: dict) -> "EpisodeRecord":
        return cls(**{k: d[k] for k in cls.__dataclass_fields__ if k in d})


def _scalar(x) -> float:
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    return float(np.asarray(x).reshape(-1)[0])


def set_depth_rendering(env, on: bool) -> bool:
    """Turn the depth cameras of a depth-obs env on or off for the following steps; returns the
    previous setting. (The env renders inside ``step`` whenever its obs mode asks for depth; this
    flips that switch on the unwrapped ManiSkill env's parsed obs mode.)"""
    visual = env.unwrapped.obs_mode_struct.visual
    prev = bool(visual.depth)
    visual.depth = bool(on)
    return prev


def generic_failure_reason(env, task: str, ever_grasped: bool, targets_done: int, num_targets: int) -> str:
    """A failure reason read from the final privileged state (for actors without their own)."""
    from workbench.scenes.tasks import OPEN_MIN

    u = env.unwrapped
    if hasattr(u, "failure_reason"):  # a sub-task env knows its own check
        return u.failure_reason(ever_grasped)
    prefix = f"target {targets_done + 1}/{num_targets}: " if num_targets > 1 else ""
    if u.is_holding():
        return prefix + "holding the object at the step limit (not placed)"
    if task == "nav-open-pick-nav-place" and not ever_grasped and u.drawer_opening() < OPEN_MIN:
        return prefix + "drawer never opened"
    if not ever_grasped and task != "nav-place":
        return prefix + "object never grasped"
    return prefix + "object released away from the target"


class VideoWriter:
    """Head depth (colourised) beside a top-down view of the layout, one frame per step, mp4."""

    def __init__(self, path: Path, env, fps: int = 20, size: int = 320):
        import cv2
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        from workbench.scenes.render import draw_layout

        self.cv2 = cv2
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.size = size
        u = env.unwrapped
        self.max_depth = float(u.max_depth)
        fig, ax = plt.subplots(figsize=(4, 4), dpi=size / 4)
        draw_layout(ax, u.layout, show_free=True)
        ax.set_axis_off()
        fig.subplots_adjust(0, 0, 1, 1)
        fig.canvas.draw()
        self.background = np.asarray(fig.canvas.buffer_rgba())[..., :3][..., ::-1].copy()  # BGR
        self.to_pixels = lambda xy: ax.transData.transform(np.asarray(xy, float))
        self.height = self.background.shape[0]
        plt.close(fig)
        self.tmp = self.path.with_name(self.path.stem + ".tmp.mp4")
        self.writer = cv2.VideoWriter(
            str(self.tmp), cv2.VideoWriter_fourcc(*"mp4v"), fps, (self.background.shape[1] + self.height, self.height)
        )

    def _px(self, xy) -> tuple[int, int]:
        x, y = self.to_pixels(xy)
        return int(x), int(self.height - y)

    def add(self, env, obs: dict, step: int) -> None:
        cv2, u = self.cv2, env.unwrapped
        depth = obs["head_depth"]
        depth = depth.detach().cpu().numpy() if hasattr(depth, "detach") else np.asarray(depth)
        d8 = (np.clip(depth.reshape(depth.shape[-2:]) / self.max_depth, 0, 1) * 255).astype(np.uint8)
        head = cv2.resize(
            cv2.applyColorMap(d8, cv2.COLORMAP_VIRIDIS), (self.height, self.height), interpolation=cv2.INTER_NEAREST
        )
        top = self.background.copy()
        b = u.base_pose()
        scale = abs(self.to_pixels([1.0, 0.0])[0] - self.to_pixels([0.0, 0.0])[0])
        cv2.circle(top, self._px(b[:2]), max(2, int(0.288 * scale)), (180, 119, 31), 2)
        cv2.line(
            top, self._px(b[:2]), self._px(b[:2] + 0.4 * np.array([np.cos(b[2]), np.sin(b[2])])), (180, 119, 31), 2
        )
        cv2.circle(top, self._px(u.object_world()[:2]), 4, (40, 39, 214), -1)
        cv2.drawMarker(top, self._px(u.target_world()[:2]), (44, 160, 44), cv2.MARKER_STAR, 12, 2)
        frame = np.concatenate([head, top], axis=1)
        cv2.putText(frame, f"t={step}", (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1)
        self.writer.write(frame)

    def close(self) -> Path:
        self.writer.release()
        self.tmp.replace(self.path)
        return self.path


def run_episode(
    env,
    actor: Actor,
    *,
    task: str,
    method: str,
    seed: int,
    episode_index: int,
    layout_seed: int,
    episode_seed: int,
    num_targets: int = 1,
    max_steps: int = DEFAULT_MAX_STEPS,
    video_path: Path | None = None,
) -> EpisodeRecord:
    """One episode: reset the env at (``layout_seed``, ``episode_seed``), run ``actor`` until
    success, env truncation or ``max_steps``; optionally write an mp4 to ``video_path``."""
    if max_steps < 1:
        raise ValueError(f"max_steps must be >= 1, got {max_steps}")
    t0 = time.time()
    u = env.unwrapped
    depth_env = "depth" in str(getattr(u, "obs_mode", ""))  # the mode asked for, whatever the switch says now
    if depth_env:
        set_depth_rendering(env, True)
    obs, info = env.reset(seed=int(episode_seed), options={"layout_seed": int(layout_seed)})
    actor.reset(env, obs, seed)
    video = VideoWriter(video_path, env) if video_path is not None else None
    if video is not None:
        video.add(env, obs, 0)
    steps, rendered, success, ever_grasped = 0, 1 if depth_env else 0, False, False
    targets_done = 0
    try:
        while steps < max_steps:
            action = actor.act(env, obs)
            render_next = video is not None or (actor.needs_depth and actor.needs_observation())
            if depth_env:
                set_depth_rendering(env, render_next)
            obs, reward, terminated, truncated, info = env.step(np.asarray(action, np.float32))
            steps += 1
            rendered += int(depth_env and render_next)
            if not render_next and actor.needs_depth:
                obs = None  # the actor said it will not read this one
            if video is not None:
                video.add(env, obs, steps)
            ever_grasped = ever_grasped or bool(_scalar(info["is_grasped"]))
            targets_done = int(_scalar(info["targets_done"]))
            # info["success"] is the env's own check: the task's in a task env, the sub-task's in a
            # Sub* env (where ManiSkill terminates on it while task_success stays false)
            success = bool(_scalar(info["success"]))
            if success or bool(_scalar(terminated)) or bool(_scalar(truncated)):
                break
            if getattr(actor, "gave_up", None) is not None and actor.gave_up():
                break  # a privileged plan whose skill failed: nothing would change until the limit
    finally:
        if depth_env:
            set_depth_rendering(env, True)
    reason = None
    if not success:
        reason = actor.failure_reason(env)
        if hasattr(env.unwrapped, "failure_reason") and (reason is None or reason.startswith("in skill")):
            reason = None  # in a sub-task env its own check says more than "in skill <mode>"
        reason = reason or generic_failure_reason(env, task, ever_grasped, targets_done, num_targets)
        if steps >= max_steps and not (getattr(actor, "gave_up", None) is not None and actor.gave_up()):
            reason = f"step limit {max_steps}: {reason}"
    video_file = str(video.close()) if video is not None else None
    end_state = episode_end_state(env)
    return EpisodeRecord(
        task=task,
        method=method,
        seed=int(seed),
        episode_index=int(episode_index),
        layout_seed=int(layout_seed),
        episode_seed=int(episode_seed),
        num_targets=int(num_targets),
        max_steps=int(max_steps),
        steps=steps,
        success=success,
        targets_done=targets_done,
        failure_reason=reason,
        wall_s=round(time.time() - t0, 3),
        rendered_steps=rendered,
        actor=actor.summary(),
        video=video_file,
        end_state=end_state,
    )


def episode_end_state(env) -> dict:
    """The world state an episode record keeps (see :attr:`EpisodeRecord.end_state`)."""
    u = env.unwrapped
    return {
        "base_pose": [round(float(v), 5) for v in u.base_pose()],
        "object": [round(float(v), 5) for v in u.object_world()],
    }


__all__ = [
    "Actor",
    "AgentActor",
    "DEFAULT_MAX_STEPS",
    "EpisodeRecord",
    "VideoWriter",
    "episode_end_state",
    "generic_failure_reason",
    "run_episode",
    "set_depth_rendering",
]
