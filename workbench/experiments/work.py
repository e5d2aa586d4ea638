"""The work a table needs (:class:`TableWork`): the main agent, the BC skills, the full-task demos and
Skill Transformers, the task-specific agents and each evaluation cell, every step skipped when the
run folder already holds it; :class:`ArchivedTableWork` writes tables from an archive's finished
cells alone. :mod:`workbench.experiments.run` and :mod:`workbench.experiments.skills` use it."""

from __future__ import annotations

import json
import math
from pathlib import Path

from workbench.presets import EXPERIMENT_PRESETS
from workbench.runners.evaluation import EvalSpec, layouts_of_run


class TableWork:
    """Everything a table needs, each step skipped when the run folder already holds it."""

    def __init__(
        self,
        run_dir: Path,
        scale: str,
        device: str = "cpu",
        progress: bool = True,
        video: bool = False,
        archive: Path | None = None,
    ):
        self.run_dir, self.scale_name, self.device, self.progress = Path(run_dir), scale, device, progress
        self.video = video
        self.scale = EXPERIMENT_PRESETS[scale]
        # an earlier session's work (workbench.experiments.archive): its weights now, so finished training
        # is skipped; each of its cells when that cell comes up, replayed against the weights then
        self.archive = None if archive is None else Path(archive)
        if self.archive is not None and self.archive.is_dir():  # a new archive starts empty
            from workbench.experiments.archive import restore_files

            restore_files(self.archive, self.run_dir)

    def main_agent(self) -> None:
        from workbench.stages import run_stages

        run_stages(self.run_dir, self.scale_name, self.device, "uncertainty", progress=self.progress)

    def softmax_critic(self) -> None:
        from workbench.stages import critic_done, train_critic

        self.main_agent()
        if not critic_done(self.run_dir, "softmax"):
            train_critic(self.run_dir, self.scale_name, "softmax", self.device, self.progress)

    def bc_skills(self, task: str) -> None:
        from workbench.models.baselines.bc import split_demos_by_mode
        from workbench.scenes.experts import TASK_PLANS
        from workbench.stages import policy_done, train_policy

        self.main_agent()
        modes = sorted(set(TASK_PLANS[task].sequence(2)))
        for mode_dir in split_demos_by_mode(self.run_dir, modes).values():
            if not policy_done(mode_dir):  # on the main policy's input scale (normalizer_state_of says why)
                train_policy(
                    mode_dir,
                    self.scale_name,
                    self.device,
                    self.progress,
                    normalization_from=self.run_dir,
                    **self._bc_steps(mode_dir),
                )

    def _bc_steps(self, mode_dir: Path) -> dict:
        """The ``steps`` override of one BC skill (see :attr:`~workbench.presets.ExperimentPreset.bc_epochs`)."""
        if self.scale.bc_epochs is None:
            return {} if self.scale.bc_steps is None else {"steps": self.scale.bc_steps}
        return self._steps_for_epochs(mode_dir, self.scale.bc_epochs)

    def _steps_for_epochs(self, run_dir: Path, epochs: float | str) -> dict:
        """The ``steps`` override that makes ``epochs`` passes over ``run_dir``'s demos ("main": as
        many as the main policy made of all of them)."""
        from workbench.models.policy_run import bc_steps_for_epochs, policy_epochs

        if epochs == "main":
            epochs = policy_epochs(self.run_dir)
        return {"steps": bc_steps_for_epochs(run_dir, float(epochs), self.scale_name)}

    def full_task_demos(self) -> Path:
        from workbench.data.demos import find_full_task_trajectory
        from workbench.stages import collect_demos

        try:
            return find_full_task_trajectory(self.run_dir)
        except FileNotFoundError:
            pass
        extra = {"full_task": True}
        if self.scale.full_task_per_task is not None:
            extra["per_mode"] = self.scale.full_task_per_task
        layouts = layouts_of_run(self.run_dir)
        if layouts:
            extra["num_layouts"] = layouts
        collect_demos(self.run_dir, self.scale_name, self.progress, **extra)
        return find_full_task_trajectory(self.run_dir)

    def skill_transformer(self, task: str) -> None:
        from workbench.data.demos import load_behavior_labels, load_episodes
        from workbench.models.baselines.skill_transformer import (
            SkillTransformerConfig,
            load_skill_labels,
            skill_transformer_dir,
            skill_transformer_done,
            train_skill_transformer,
        )

        out = skill_transformer_dir(self.run_dir, task)
        if skill_transformer_done(out):
            return
        path = self.full_task_demos()
        ids = [i for i, kind in load_behavior_labels(path).items() if kind == task]
        if not ids:
            raise ValueError(f"{path}: no full-task demos of {task}")
        episodes = load_episodes(path, episode_ids=ids)
        first = episodes[0].obs
        depth = (
            {"depth_keys": ()} if "head_depth" not in first else {"depth_shape": tuple(first["head_depth"].shape[1:])}
        )
        small = self.scale_name == "smoke"
        steps = self.scale.st_steps
        if self.scale.st_epochs is not None:  # every learned baseline trains the main policy's epochs
            from workbench.models.policy_run import policy_epochs

            epochs = policy_epochs(self.run_dir) if self.scale.st_epochs == "main" else float(self.scale.st_epochs)
            batch = SkillTransformerConfig().batch_size
            steps = max(1, math.ceil(epochs * sum(ep.length for ep in episodes) / batch))
        cfg = SkillTransformerConfig(
            **depth,
            **self._method_inputs(first),
            steps=steps,
            **(dict(d_model=32, num_heads=2, layers=1, cnn_channels=(8, 16), batch_size=16) if small else {}),
        )
        train_skill_transformer(episodes, load_skill_labels(path, episodes), cfg, out, self.device, self.progress)

    def _method_inputs(self, obs: dict) -> dict:
        """The main policy's low-dim keys and their scaling, so the Skill Transformer reads what
        the method reads (the keys the full-task demos hold; the paper's four without a policy)."""
        from workbench.models.policy_run import policy_checkpoint_meta

        meta = policy_checkpoint_meta(self.run_dir)
        if meta is None:
            return {}
        c = meta["config"]
        return {
            "state_keys": tuple(k for k in c["state_keys"] if k in obs),
            "position_log_m": float(c.get("position_log_m", 0.0)),
            "log_angles": bool(c.get("log_angles", False)),
        }

    def task_specific_agent(self, task: str) -> Path:
        from workbench.data.demos import find_trajectory, load_behavior_labels, load_episodes, write_episodes
        from workbench.scenes.tasks import TASK_MODES
        from workbench.stages import critic_done, policy_done, run_stages, train_critic, train_policy

        self.main_agent()
        sub = self.run_dir / "task-specific" / task
        src = find_trajectory(self.run_dir)
        dst = sub / "demos" / src.name
        if not dst.exists():
            labels = load_behavior_labels(src)  # selects the data set only; training never sees labels
            ids = [i for i, m in labels.items() if m in TASK_MODES[task]]
            write_episodes(
                dst,
                load_episodes(src, episode_ids=ids),
                [labels[i] for i in ids],
                env_info={"source": str(src), "modes": list(TASK_MODES[task])},
            )
            seeds = self.run_dir / "demos" / "episode_seeds.json"
            if seeds.exists():
                (sub / "demos" / seeds.name).write_text(seeds.read_text())
        if self.scale.task_specific_epochs is None:
            run_stages(
                sub,
                self.scale_name,
                self.device,
                "uncertainty",
                stages=("train-policy", "train-critic"),
                progress=self.progress,
            )
            return sub
        if not policy_done(sub):  # the main policy's epochs of its own demos, as the BC skills
            train_policy(
                sub,
                self.scale_name,
                self.device,
                self.progress,
                **self._steps_for_epochs(sub, self.scale.task_specific_epochs),
            )
        if not critic_done(sub, "uncertainty"):
            train_critic(sub, self.scale_name, "uncertainty", self.device, self.progress)
        return sub

    # -------------------------------------------------------------------------------- evals
    def evaluate(
        self,
        task: str,
        method: str,
        num_targets: int = 1,
        label: str | None = None,
        policy_run_dir: Path | None = None,
        unseen: bool = False,
    ) -> dict:
        """One cell: every method of a table gets the same episodes (episode j: the same layout and
        start state), so cells pair episode by episode."""
        from workbench.runners.evaluation import evaluate_method

        s = self.scale
        spec = self._spec(task, method, num_targets, label, unseen)
        carried = None if self.archive is None else self.archive / "eval" / spec.name / "results.json"
        if carried is not None and carried.is_file():
            from workbench.experiments.archive import restore_cell

            r = restore_cell(carried, self.run_dir, verify=1, device=self.device)
            if r.outcome == "mismatch":
                raise ValueError(
                    f"{carried}: the archived cell does not replay with this run's weights "
                    f"({r.detail}); move it aside to evaluate the cell afresh"
                )
        res = evaluate_method(
            spec,
            self.run_dir,
            device=self.device,
            num_candidates=s.num_candidates,
            progress=self.progress,
            policy_run_dir=policy_run_dir,
            video=self.video,
            workers=s.eval_workers if self.device == "cpu" else 1,
        )
        if self.archive is not None:
            from workbench.experiments.archive import archive_run

            archive_run(self.run_dir, self.archive)
        return res

    def _spec(self, task: str, method: str, num_targets: int, label: str | None, unseen: bool) -> EvalSpec:
        s = self.scale
        return EvalSpec(
            task=task,
            method=method,
            seeds=list(range(s.seeds)),
            episodes=s.episodes,
            num_targets=num_targets,
            num_layouts=layouts_of_run(self.run_dir) or 4,
            unseen_layouts=unseen,
            max_steps=s.step_limit(task, num_targets),
            scale=self.scale_name,
            label=label,
        )


class ArchivedTableWork(TableWork):
    """A table written from an archive's finished cells alone: no training, no evaluation.

    Why: at ``cpu`` scale the set takes several sessions, and weights trained again in a later
    session need not match the bytes an archived cell came from (the BC skills are not archived,
    and re-training them in another session gave other episodes), so replaying every cell before
    writing a table would refuse cells that are sound. Each cell keeps its per-episode records and
    the actor that made it; a cell the archive lacks is an error naming it."""

    def __init__(self, run_dir: Path, scale: str, archive: Path):
        if not Path(archive, "eval").is_dir():
            raise FileNotFoundError(f"{archive}/eval: no archived cells to write tables from")
        super().__init__(run_dir, scale, archive=None)
        self.archive = Path(archive)

    def main_agent(self) -> None:
        pass

    softmax_critic = main_agent

    def bc_skills(self, task: str) -> None:
        pass

    skill_transformer = bc_skills

    def task_specific_agent(self, task: str) -> Path:
        return self.run_dir / "task-specific" / task

    def evaluate(
        self,
        task: str,
        method: str,
        num_targets: int = 1,
        label: str | None = None,
        policy_run_dir: Path | None = None,
        unseen: bool = False,
    ) -> dict:

        spec = self._spec(task, method, num_targets, label, unseen)
        path = self.archive / "eval" / spec.name / "results.json"
        if not path.is_file():
            raise FileNotFoundError(f"{path}: the archive lacks this cell; evaluate it with --archive first")
        res = json.loads(path.read_text())
        want = len(spec.seeds) * spec.episodes
        if len(res.get("episodes") or []) != want:
            raise ValueError(f"{path}: {len(res.get('episodes') or [])} episode records, expected {want}")
        return res


__all__ = ["ArchivedTableWork", "TableWork"]
