"""Skill-Transformer baseline: full-task imitation that predicts the skill and the action each step.

As in Skill Transformer (Huang et al. 2023), one transformer reads the recent observation
history and has two heads: a **skill head** (classification over the six behaviour modes,
cross-entropy) and an **action head** conditioned on the skill (deterministic regression of
the 10-number action, MSE; the binary gripper is thresholded by the env). Training uses teacher
forcing (the true skill conditions the action head); at test time the predicted skill does.
It is trained per task on skill-labeled complete-task demonstrations from the oracle-expert
system (``collect --full-task``), with the same observations (state + two depth cameras) and
the same action space as the method: the experiments give it the main policy's state keys,
position scaling and depth keys (the cpu preset: state, range scan and the map's path keys, no
depth; with the paper's list of four keys alone the policy cannot find a doorway: docs/findings.md,
"Observation keys beyond the paper's list").
It acts every control step (no chunking), so it reads (and renders, with depth) every observation.

Architecture: the shared :class:`~workbench.models.encoders.ObservationEncoder` turns the C
context frames into tokens; a learned skill token and action token join them through
``layers`` self-attention layers; the skill token gives the logits, the action token plus the
embedding of the (true or predicted) skill gives the action. Checkpoint:
``<run>/baselines/skill-transformer/<task>/`` (:mod:`workbench.models.checkpoint`).
"""

from __future__ import annotations

import json
from collections import deque
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Sequence

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from workbench.data.episodes import ACTION_DIM, DEPTH_KEYS, STATE_KEYS, Episode
from workbench.models.checkpoint import latest_checkpoint, load_checkpoint, save_checkpoint
from workbench.models.encoders import ObservationEncoder
from workbench.models.normalization import Normalizer, fit_normalization
from workbench.obs_spec import state_dim
from workbench.scenes.tasks import BEHAVIOR_MODES

CHECKPOINT_KIND = "skill_transformer"
#: Steps between the checkpoints a killed training resumes from (weights, optimizer, batch sampler).
CHECKPOINT_EVERY = 1000


@dataclass
class SkillTransformerConfig:
    context: int = 4
    """Observations in the history window (the current one and C-1 before it)."""
    depth_shape: tuple[int, int] = (64, 64)
    """(height, width) of the depth images (must match the dataset)."""
    depth_keys: tuple[str, ...] = DEPTH_KEYS
    """Depth cameras."""
    state_keys: tuple[str, ...] = STATE_KEYS
    """Low-dim observation keys, concatenated in order (the method's: ``FlowPolicyConfig.state_keys``)."""
    position_log_m: float = 0.0
    """Signed-log scale of positions before standardisation (0: none; as the policy's)."""
    log_angles: bool = False
    """Also log-scale the yaw sines (as the policy's)."""
    cnn_channels: tuple[int, ...] = (16, 32, 64, 64)
    """Channels of each depth CNN."""
    d_model: int = 128
    """Token width."""
    num_heads: int = 4
    """Attention heads."""
    layers: int = 3
    """Self-attention layers."""
    skills: tuple[str, ...] = BEHAVIOR_MODES
    """Skill vocabulary of the skill head."""
    skill_loss_weight: float = 1.0
    """Weight of the skill cross-entropy beside the action MSE."""
    depth_max_m: float = 10.0
    """Depth clip before normalisation."""
    steps: int = 2000
    """Training steps."""
    batch_size: int = 64
    """Samples per step."""
    lr: float = 3e-4
    """AdamW learning rate."""
    seed: int = 0
    """Seed of initialisation and batches."""

    def __post_init__(self) -> None:
        self.depth_shape = tuple(self.depth_shape)
        self.depth_keys = tuple(self.depth_keys)
        self.state_keys = tuple(self.state_keys)
        self.cnn_channels = tuple(self.cnn_channels)
        self.skills = tuple(self.skills)
        for name in ("context", "d_model", "num_heads", "layers", "steps", "batch_size"):
            if getattr(self, name) < 1:
                raise ValueError(f"SkillTransformerConfig.{name} must be >= 1, got {getattr(self, name)}")

    def to_dict(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, d: dict) -> "SkillTransformerConfig":
        unknown = set(d) - {f.name for f in fields(cls)}
        if unknown:
            raise ValueError(f"SkillTransformerConfig: unknown key(s) {sorted(unknown)}")
        return cls(**d)


class SkillTransformer(nn.Module):
    def __init__(self, config: SkillTransformerConfig):
        super().__init__()
        self.config = c = config
        d = c.d_model
        self.normalizer = Normalizer(
            c.depth_keys,
            c.state_keys,
            depth_max_m=c.depth_max_m,
            position_log_m=c.position_log_m,
            log_angles=c.log_angles,
        )
        self.encoder = ObservationEncoder(
            d, c.context, c.depth_shape, c.depth_keys, state_dim=state_dim(c.state_keys), cnn_channels=c.cnn_channels
        )
        self.queries = nn.Parameter(torch.randn(2, d) * 0.02)  # skill token, action token
        self.transformer = nn.TransformerEncoder(
            nn.TransformerEncoderLayer(
                d, c.num_heads, 4 * d, 0.0, activation="gelu", batch_first=True, norm_first=True
            ),
            c.layers,
            enable_nested_tensor=False,
        )
        self.norm = nn.LayerNorm(d)
        self.skill_head = nn.Linear(d, len(c.skills))
        self.skill_embed = nn.Embedding(len(c.skills), d)
        self.action_head = nn.Sequential(nn.Linear(2 * d, 2 * d), nn.GELU(), nn.Linear(2 * d, ACTION_DIM))

    def features(self, obs: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        tokens = self.encoder(self.normalizer.normalize_obs(obs))
        q = self.queries.unsqueeze(0).expand(tokens.shape[0], -1, -1)
        h = self.norm(self.transformer(torch.cat([q, tokens], dim=1)))
        return h[:, 0], h[:, 1]

    def forward(self, obs: dict[str, torch.Tensor], skill: torch.Tensor | None = None):
        """(skill logits (B, S), normalised action (B, 10)); ``skill`` (B,) teacher-forces the action head."""
        hs, ha = self.features(obs)
        logits = self.skill_head(hs)
        k = logits.argmax(-1) if skill is None else skill
        return logits, self.action_head(torch.cat([ha, self.skill_embed(k)], dim=-1))

    def loss(self, obs, actions: torch.Tensor, skills: torch.Tensor) -> tuple[torch.Tensor, dict]:
        logits, pred = self(obs, skills)
        target = self.normalizer.normalize_actions(actions)
        ce = F.cross_entropy(logits, skills)
        mse = F.mse_loss(pred, target)
        return mse + self.config.skill_loss_weight * ce, {
            "ce": float(ce.detach()),
            "mse": float(mse.detach()),
            "skill_acc": float((logits.argmax(-1) == skills).float().mean()),
        }

    @torch.no_grad()
    def predict(self, obs: dict[str, torch.Tensor]) -> tuple[np.ndarray, int]:
        """Raw action (B, 10) clipped to [-1, 1] and the predicted skill index of row 0."""
        logits, pred = self(obs)
        return self.normalizer.unnormalize_actions(pred).clamp(-1, 1).cpu().numpy(), int(logits[0].argmax())


# ------------------------------------------------------------------------------------ data
def load_skill_labels(path: Path | str, episodes: Sequence[Episode]) -> dict[int, np.ndarray]:
    """Per-step skill labels of full-task demos: ``episode_id -> (T,) skill names``. Read from the
    trajectory json (``episodes[i]["skills"]``: a list of T names, or run-length segments
    ``[[name, num_steps], ...]``) or the h5 (``traj_<i>/skill``: int8 indices into ``BEHAVIOR_MODES``, as ``collect --full-task`` writes). Baselines only."""
    import h5py

    path = Path(path)
    from workbench.data.demos import read_trajectory_meta

    meta = read_trajectory_meta(path)
    by_id = {int(e["episode_id"]): e for e in meta["episodes"]}
    out = {}
    with h5py.File(path, "r") as f:
        for ep in episodes:
            rec = by_id.get(ep.episode_id, {})
            labels = rec.get("skills")
            if labels is None and f"traj_{ep.episode_id}/skill" in f:  # int8 indices into BEHAVIOR_MODES
                labels = [BEHAVIOR_MODES[int(i)] for i in f[f"traj_{ep.episode_id}/skill"][()]]
            if labels is None:
                raise ValueError(
                    f"{path}: episode {ep.episode_id} has no per-step skill labels "
                    f"(collect it with `workbench collect --full-task`)"
                )
            if labels and isinstance(labels[0], (list, tuple)):
                labels = [name for name, n in labels for _ in range(int(n))]
            if len(labels) != ep.length:
                raise ValueError(
                    f"{path}: episode {ep.episode_id} has {len(labels)} skill labels for {ep.length} steps"
                )
            out[ep.episode_id] = np.asarray(labels)
    return out


def _context_batch(episodes, rows_ep, rows_t, config: SkillTransformerConfig):
    from workbench.models.planning import gather_contexts

    return gather_contexts(episodes, rows_ep, rows_t, config.context, list(config.state_keys) + list(config.depth_keys))


def train_skill_transformer(
    episodes: list[Episode],
    skill_labels: dict[int, np.ndarray],
    config: SkillTransformerConfig,
    out_dir: Path | str,
    device: str = "cpu",
    progress: bool = True,
) -> Path:
    """Train and checkpoint (atomically) under ``out_dir`` every :data:`CHECKPOINT_EVERY` steps; a
    finished checkpoint is kept (skip), an unfinished one resumed (same batches, same result)."""
    from tqdm.auto import tqdm

    from workbench.system import numeric

    numeric.configure_torch("training")  # a fixed thread count in record mode (workbench/numeric.py)

    out_dir = Path(out_dir)
    last = latest_checkpoint(out_dir) if out_dir.exists() else None
    start = 0
    if last is not None:
        ckpt = load_checkpoint(last, device, kind=CHECKPOINT_KIND)
        if ckpt.step >= config.steps:
            return last
        if ckpt.config != config.to_dict():
            raise ValueError(
                f"{last}: cannot resume, the checkpoint's config differs from this run's "
                "(use a new folder or the old settings)"
            )
        start = ckpt.step
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    model = SkillTransformer(config)
    model.normalizer.load_stats(
        fit_normalization(
            episodes,
            depth_max_m=config.depth_max_m,
            depth_keys=config.depth_keys,
            state_keys=config.state_keys,
            position_log_m=config.position_log_m,
            log_angles=config.log_angles,
        )
    )
    model.to(device).train()
    skill_id = {s: i for i, s in enumerate(config.skills)}
    ep_idx = np.concatenate([np.full(ep.length, e) for e, ep in enumerate(episodes)])
    t_idx = np.concatenate([np.arange(ep.length) for ep in episodes])
    skills = np.concatenate([[skill_id[s] for s in skill_labels[ep.episode_id]] for ep in episodes])
    opt = torch.optim.AdamW(model.parameters(), lr=config.lr, weight_decay=1e-4)
    if start:  # the weights, the optimizer and the batch sampler where the last checkpoint left them
        model.load_state_dict(ckpt.tensors["model"])
        opt.load_state_dict(ckpt.optimizer_state)
        rng.bit_generator.state = ckpt.extra["rng_state"]
    bar = tqdm(
        range(start, config.steps), desc="skill-transformer", disable=not progress, initial=start, total=config.steps
    )
    stats = {}
    for step in bar:
        rows = rng.integers(len(t_idx), size=config.batch_size)
        obs = {
            k: torch.as_tensor(v, device=device)
            for k, v in _context_batch(episodes, ep_idx[rows], t_idx[rows], config).items()
        }
        acts = torch.as_tensor(
            np.stack([episodes[e].actions[t] for e, t in zip(ep_idx[rows], t_idx[rows])]), device=device
        )
        loss, stats = model.loss(obs, acts, torch.as_tensor(skills[rows], device=device))
        opt.zero_grad()
        loss.backward()
        opt.step()
        bar.set_postfix(loss=f"{float(loss.detach()):.3f}", acc=f"{stats['skill_acc']:.2f}")
        done = step + 1
        if done % CHECKPOINT_EVERY == 0 and done < config.steps:
            save_checkpoint(
                out_dir,
                kind=CHECKPOINT_KIND,
                step=done,
                config=config.to_dict(),
                tensors={"model": model.state_dict()},
                optimizer=opt,
                extra={"rng_state": rng.bit_generator.state, "episodes": len(episodes)},
            )
    model.eval()
    return save_checkpoint(
        out_dir,
        kind=CHECKPOINT_KIND,
        step=config.steps,
        config=config.to_dict(),
        tensors={"model": model.state_dict()},
        extra={"final": stats, "episodes": len(episodes)},
    )


def skill_transformer_done(out_dir: Path | str) -> bool:
    """Whether ``out_dir`` holds a finished Skill Transformer (not a checkpoint to resume)."""
    last = latest_checkpoint(out_dir) if Path(out_dir).is_dir() else None
    return last is not None and "final" in json.loads((last / "config.json").read_text()).get("extra", {})


def load_skill_transformer(path: Path | str, device: str = "cpu") -> SkillTransformer:
    ckpt = load_checkpoint(path, device, kind=CHECKPOINT_KIND)
    model = SkillTransformer(SkillTransformerConfig.from_dict(ckpt.config))
    model.load_state_dict(ckpt.tensors["model"])
    return model.to(device).eval()


def skill_transformer_dir(run_dir: Path | str, task: str) -> Path:
    from workbench.vocabulary import RunPaths

    return RunPaths(run_dir).skill_transformer(task)


# ------------------------------------------------------------------------------------ actor
class SkillTransformerActor:
    """Acts every step from the last C observations (start-padded like training)."""

    name = "skill-transformer"
    stochastic = False  # deterministic heads: the seed changes nothing
    needs_depth = True

    def __init__(self, model: SkillTransformer, device: str = "cpu"):

        self.model = model
        self.device = device
        self.needs_depth = bool(model.config.depth_keys)  # a state-only model runs in a state env
        self.depth_resolution = int(model.config.depth_shape[0])
        self._deque = deque
        self.skills_seen: list[str] = []

    def reset(self, env, obs, seed):
        from workbench.obs_spec import obs_to_numpy

        self.buffer = self._deque([obs_to_numpy(obs)] * self.model.config.context, maxlen=self.model.config.context)
        self.first = True
        self.skills_seen = []

    def act(self, env, obs):
        from workbench.obs_spec import obs_to_numpy

        if not self.first:
            self.buffer.append(obs_to_numpy(obs))
        self.first = False
        frames = list(self.buffer)
        ctx = {
            k: torch.as_tensor(np.stack([f[k] for f in frames]), device=self.device).unsqueeze(0)
            for k in list(self.model.config.state_keys) + list(self.model.config.depth_keys)
        }
        action, skill = self.model.predict(ctx)
        name = self.model.config.skills[skill]
        if not self.skills_seen or self.skills_seen[-1] != name:
            self.skills_seen.append(name)
        return action[0]

    def needs_observation(self) -> bool:
        return True

    def failure_reason(self, env) -> str | None:
        return f"last predicted skill {self.skills_seen[-1]}" if self.skills_seen else None

    def summary(self) -> dict:
        return {"skill_switches": max(0, len(self.skills_seen) - 1), "skills": self.skills_seen[:50]}


def load_skill_transformer_actor(run_dir: Path | str, task: str, device: str = "cpu") -> SkillTransformerActor:
    d = skill_transformer_dir(run_dir, task)
    if not d.exists() or latest_checkpoint(d) is None:
        raise FileNotFoundError(f"{d}: no Skill-Transformer checkpoint for {task} (run `workbench experiment table1`)")
    return SkillTransformerActor(load_skill_transformer(d, device), device)


__all__ = [
    "SkillTransformer",
    "SkillTransformerActor",
    "SkillTransformerConfig",
    "load_skill_labels",
    "load_skill_transformer",
    "load_skill_transformer_actor",
    "skill_transformer_dir",
    "train_skill_transformer",
]
