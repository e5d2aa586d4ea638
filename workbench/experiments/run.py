"""The paper's four tables and the return-propagation figure, end to end (collect, train, eval).

``run_experiment(name, run_dir, scale)`` runs what a table needs, skipping what the run folder
already holds (every stage resumes: collection shards, policy/critic checkpoints, per-episode
eval records), then writes ``<run>/tables/<name>.md`` (the paper's layout: every cell's rate,
95 % Wilson interval and successes / episodes, ``mean ± std`` over seeds where there are several,
the paper's numbers beside ours, the paired comparisons) and ``<run>/tables/<name>.csv`` / ``.json``.

What each table needs (one main run folder; everything else lives inside it):

* table1: main run (6-mode demos, policy, uncertainty critic); BC skills per mode
  (``baselines/oracle-bc/<mode>``, on the main policy's normalisation statistics); full-task skill-labeled demos (``demos/full_task``) and one
  Skill Transformer per task; evals of oracle-expert, oracle-bc, skill-transformer, ours on 3 tasks.
* table2 (Nav-Open-Pick-Nav-Place): single, random, softmax (a softmax critic), ours.
* table3: a task-specific agent per task (``task-specific/<task>``: policy + critic trained only
  on the demos of the modes the task needs) vs the full-repertoire agent (= table1's ours).
* table4: chained targets (``num_targets=5``) on Nav-Pick-Nav-Place: oracle-expert, oracle-bc,
  skill-transformer, ours; the rate of completing up to each target.
* returns-figure: return targets along nav-to-place, nav-to-pick and place demos, plain returns
  (iteration 0) vs after in-sample planning (last iteration), from ``critic-uncertainty/returns``.
* skills: every behaviour mode on its own (:mod:`workbench.skills_table`): ours, single,
  oracle-bc and oracle-expert from each sub-task's start distribution, in training and unseen
  layouts, 50 start states a cell at ``cpu`` scale (``--episodes`` overrides).

Every cell of a table runs the same held-out episodes (episode j: layout ``j % layouts`` of the
training houses, or unseen house ``1,000,000 + j``, and episode seed ``100,000,000 + j``), so
methods pair episode by episode: tables 1, 2, 3 and 4 print the paired difference and the exact
McNemar p of their comparisons (:mod:`workbench.tables`, :mod:`workbench.rates`). Table 1 has a
second block on unseen layouts.

Scales (evaluation part; ``SCALES``):

=======  =====  ========  =====================================  ========================
scale    seeds  episodes  step limit (nav-place / npnp / nopnp)  chained (5 targets)
=======  =====  ========  =====================================  ========================
smoke    2      1         900 / 1800 / 2700                      5000
cpu      1      50        900 / 1800 / 2700                      5000
paper    3      100       5000 / 5000 / 5000 (the paper's)       5000
=======  =====  ========  =====================================  ========================

Statistics at ``cpu`` scale: 1 seed x 50 episodes = 50 distinct episodes per cell (one trained
agent; its sampling noise is seeded), so a cell is a binomial rate with a 95 % Wilson interval of
about +-13 points near 50 % (25/50 -> [37, 63]) and +-8 near 90 % (45/50 -> [79, 96]); a paired
comparison resolves what the discordant episodes say (10 against 2 of 50: p = 0.039). The
paper's 4-10 point gaps need the ``paper`` scale (300 episodes a cell, +-5.5 points near 50 %).

Cost at ``cpu`` scale on the 2-core machine (measured on ``runs/tables-cpu3``, re-made from an empty
folder on 2026-12-18: README "The paper's tables at cpu scale"): the main agent 75 min (collection
7, policy 31.5, critic 37 of which 35.5 sample the K = 16 candidates of 48,239 next contexts); the
softmax critic 1 min (it adopts those candidates,
:func:`workbench.models.train_critic.adopt_candidates`); six BC skills 33 min (3.3 / 3.3 / 4.7 / 5.1
/ 8.4 / ~8), full-task demos ~8, three Skill Transformers 5.5 / 12 / 17 (the third 29.8 min for
29,706 steps when re-trained on 2026-12-21); the task-specific agents train the main policy's epochs
of their own demos: nav-place 24.5 min (policy 11.2, critic 13), nav-pick-nav-place 47.1 (23.9 +
23), both measured 2026-12-21 on a quiet machine; nav-open-pick-nav-place ~90 (2026-12-21, a slower
day: policy 6,759 steps at 2.57 it/s ~44, critic 46.6 of which 44.9 sample 40,749 contexts).
Episodes cost ~16-18 ms a step a worker (no rendering: the cpu preset reads state and the range
scan; physics ~4 ms, the rest the K = 16 decision and the critic every 8 steps), 2 workers:
50-episode cells of ``ours`` take ~5 min (nav-place), ~10 (nav-pick-nav-place) and 14.5
(nav-open-pick-nav-place), the oracle expert 1-4.5, oracle-BC 2.7-6.3, ``single`` on
nav-open-pick-nav-place ~8. Table 1's training alone is ~2.5 h, so the set (~9 h with its 30 cells,
table 4's 5,000-step episodes and table 3's three agents) does not fit the <= 3 h asked for, nor one
working session: ``--archive`` carries the finished work from one session to the next
(:mod:`workbench.run_archive`).
"""
from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field
from pathlib import Path

from workbench.atomic import atomic_write_text
from workbench.evaluation import EvalSpec, layouts_of_run
from workbench.tables import TABLE1_METHODS, TABLE2_ROWS
from workbench.vocabulary import TASKS

TABLES = ("table1", "table2", "table3", "table4", "returns-figure", "skills")


@dataclass
class ExperimentScale:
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
    num_candidates: int = 16
    eval_workers: int = 1  # processes per evaluation (workbench eval --workers)
    extra: dict = field(default_factory=dict)


#: Episode step limits of smoke and cpu: ~1.3x the longest oracle-expert episode of 30 per task
#: (mean / max steps 503 / 678, 1,082 / 1,322, 1,638 / 2,049; benchmarks/expert_success.py --n 30),
#: so the oracle row is not cut short and a learner gets the oracle's time and a margin. The
#: paper's limit (5,000 Habitat steps) is the paper scale's.
STEP_LIMITS = {"nav-place": 900, "nav-pick-nav-place": 1800, "nav-open-pick-nav-place": 2700}
#: Five chained targets on Nav-Pick-Nav-Place: about 1,100 steps for the first, ~1,000 per extra.
CHAINED_STEP_LIMIT = 5000

SCALES = {
    "smoke": ExperimentScale(seeds=2, episodes=1, max_steps=dict(STEP_LIMITS), chained_max_steps=CHAINED_STEP_LIMIT,
                             bc_steps=60, bc_epochs=None, task_specific_epochs=None, st_steps=60,
                             st_epochs=None, full_task_per_task=2, num_candidates=4),
    "cpu": ExperimentScale(seeds=1, episodes=50, max_steps=dict(STEP_LIMITS), chained_max_steps=CHAINED_STEP_LIMIT,
                           bc_steps=None, bc_epochs="main", task_specific_epochs="main", st_steps=2000,
                           st_epochs="main", full_task_per_task=100, eval_workers=2),
    "paper": ExperimentScale(seeds=3, episodes=100, max_steps={t: 5000 for t in TASKS}, chained_max_steps=5000,
                             bc_steps=None, bc_epochs=None, task_specific_epochs=None, st_steps=50_000,
                             st_epochs=None, full_task_per_task=None),
}


# ------------------------------------------------------------------------------------ stages
class Stages:
    """Everything a table needs, each step skipped when the run folder already holds it."""

    def __init__(self, run_dir: Path, scale: str, device: str = "cpu", progress: bool = True, video: bool = False,
                 archive: Path | None = None):
        self.run_dir, self.scale_name, self.device, self.progress = Path(run_dir), scale, device, progress
        self.video = video
        self.scale = SCALES[scale]
        # an earlier session's work (workbench.run_archive): its weights now, so finished training
        # is skipped; each of its cells when that cell comes up, replayed against the weights then
        self.archive = None if archive is None else Path(archive)
        if self.archive is not None and self.archive.is_dir():  # a new archive starts empty
            from workbench.run_archive import restore_files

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
        for mode, mode_dir in split_demos_by_mode(self.run_dir, modes).items():
            if not policy_done(mode_dir):  # on the main policy's input scale (normalizer_state_of says why)
                train_policy(mode_dir, self.scale_name, self.device, self.progress, normalization_from=self.run_dir,
                             **self._bc_steps(mode_dir))

    def _bc_steps(self, mode_dir: Path) -> dict:
        """The ``steps`` override of one BC skill (see :attr:`ExperimentScale.bc_epochs`)."""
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
        from workbench.models.baselines.skill_transformer import (SkillTransformerConfig, load_skill_labels,
                                                                  skill_transformer_dir, skill_transformer_done,
                                                                  train_skill_transformer)

        out = skill_transformer_dir(self.run_dir, task)
        if skill_transformer_done(out):
            return
        path = self.full_task_demos()
        ids = [i for i, kind in load_behavior_labels(path).items() if kind == task]
        if not ids:
            raise ValueError(f"{path}: no full-task demos of {task}")
        episodes = load_episodes(path, episode_ids=ids)
        first = episodes[0].obs
        depth = {"depth_keys": ()} if "head_depth" not in first else {"depth_shape": tuple(first["head_depth"].shape[1:])}
        small = self.scale_name == "smoke"
        steps = self.scale.st_steps
        if self.scale.st_epochs is not None:  # every learned baseline trains the main policy's epochs
            from workbench.models.policy_run import policy_epochs

            epochs = policy_epochs(self.run_dir) if self.scale.st_epochs == "main" else float(self.scale.st_epochs)
            batch = SkillTransformerConfig().batch_size
            steps = max(1, math.ceil(epochs * sum(ep.length for ep in episodes) / batch))
        cfg = SkillTransformerConfig(**depth, **self._method_inputs(first), steps=steps,
                                     **(dict(d_model=32, num_heads=2, layers=1, cnn_channels=(8, 16), batch_size=16)
                                        if small else {}))
        train_skill_transformer(episodes, load_skill_labels(path, episodes), cfg, out, self.device, self.progress)

    def _method_inputs(self, obs: dict) -> dict:
        """The main policy's low-dim keys and their scaling, so the Skill Transformer reads what
        the method reads (the keys the full-task demos hold; the paper's four without a policy)."""
        from workbench.models.policy_run import policy_checkpoint_meta

        meta = policy_checkpoint_meta(self.run_dir)
        if meta is None:
            return {}
        c = meta["config"]
        return {"state_keys": tuple(k for k in c["state_keys"] if k in obs),
                "position_log_m": float(c.get("position_log_m", 0.0)), "log_angles": bool(c.get("log_angles", False))}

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
            write_episodes(dst, load_episodes(src, episode_ids=ids), [labels[i] for i in ids],
                           env_info={"source": str(src), "modes": list(TASK_MODES[task])})
            seeds = self.run_dir / "demos" / "episode_seeds.json"
            if seeds.exists():
                (sub / "demos" / seeds.name).write_text(seeds.read_text())
        if self.scale.task_specific_epochs is None:
            run_stages(sub, self.scale_name, self.device, "uncertainty", stages=("train-policy", "train-critic"),
                       progress=self.progress)
            return sub
        if not policy_done(sub):  # the main policy's epochs of its own demos, as the BC skills
            train_policy(sub, self.scale_name, self.device, self.progress,
                         **self._steps_for_epochs(sub, self.scale.task_specific_epochs))
        if not critic_done(sub, "uncertainty"):
            train_critic(sub, self.scale_name, "uncertainty", self.device, self.progress)
        return sub

    # -------------------------------------------------------------------------------- evals
    def evaluate(self, task: str, method: str, num_targets: int = 1, label: str | None = None,
                 policy_run_dir: Path | None = None, unseen: bool = False) -> dict:
        """One cell: every method of a table gets the same episodes (episode j: the same layout and
        start state), so cells pair episode by episode."""
        from workbench.evaluation import evaluate_method

        s = self.scale
        spec = self._spec(task, method, num_targets, label, unseen)
        carried = None if self.archive is None else self.archive / "eval" / spec.name / "results.json"
        if carried is not None and carried.is_file():
            from workbench.run_archive import restore_cell

            r = restore_cell(carried, self.run_dir, verify=1, device=self.device)
            if r.outcome == "mismatch":
                raise ValueError(f"{carried}: the archived cell does not replay with this run's weights "
                                 f"({r.detail}); move it aside to evaluate the cell afresh")
        res = evaluate_method(spec, self.run_dir, device=self.device, num_candidates=s.num_candidates,
                              progress=self.progress, policy_run_dir=policy_run_dir, video=self.video,
                              workers=s.eval_workers if self.device == "cpu" else 1)
        if self.archive is not None:
            from workbench.run_archive import archive_run

            archive_run(self.run_dir, self.archive)
        return res

    def _spec(self, task: str, method: str, num_targets: int, label: str | None, unseen: bool) -> EvalSpec:
        s = self.scale
        max_steps = s.chained_max_steps if num_targets > 1 else s.max_steps[task]
        return EvalSpec(task=task, method=method, seeds=list(range(s.seeds)), episodes=s.episodes,
                        num_targets=num_targets, num_layouts=layouts_of_run(self.run_dir) or 4,
                        unseen_layouts=unseen, max_steps=max_steps, scale=self.scale_name, label=label)


class ArchivedStages(Stages):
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

    def evaluate(self, task: str, method: str, num_targets: int = 1, label: str | None = None,
                 policy_run_dir: Path | None = None, unseen: bool = False) -> dict:
        import json

        spec = self._spec(task, method, num_targets, label, unseen)
        path = self.archive / "eval" / spec.name / "results.json"
        if not path.is_file():
            raise FileNotFoundError(f"{path}: the archive lacks this cell; evaluate it with --archive first")
        res = json.loads(path.read_text())
        want = len(spec.seeds) * spec.episodes
        if len(res.get("episodes") or []) != want:
            raise ValueError(f"{path}: {len(res.get('episodes') or [])} episode records, expected {want}")
        return res


# ------------------------------------------------------------------------------------ tables
#: The pairs each table compares episode by episode (table 1: ours against each baseline, per task
#: and split; table 2: every pair of variants; table 3: the two agents per task).
TABLE2_PAIRS = [("ours", "single"), ("ours", "random"), ("ours", "softmax"), ("softmax", "single"),
                ("random", "single"), ("softmax", "random")]


def run_table(name: str, run_dir: Path, scale: str, device: str = "cpu", progress: bool = True,
              video: bool = False, episodes: int | None = None, archive: Path | None = None,
              from_archive: bool = False) -> Path:
    from workbench.rates import PairedComparison
    from workbench.tables import comparisons, task_cell, write_table

    if from_archive and archive is None:
        raise ValueError("--from-archive needs --archive: the folder whose cells the tables are written from")
    st = ArchivedStages(run_dir, scale, archive) if from_archive else Stages(run_dir, scale, device, progress, video,
                                                                             archive)
    cells: dict = {}
    pairs: list[PairedComparison] = []
    if name == "table1":
        st.main_agent()
        for t in TASKS:
            st.bc_skills(t)
            st.skill_transformer(t)
        for split in ("seen", "unseen"):
            for t in TASKS:
                res = {m: st.evaluate(t, m, unseen=split == "unseen") for m in TABLE1_METHODS}
                cells.update({(split, m, t): task_cell(r) for m, r in res.items()})
                pairs += [_labelled(c, f"{t} {split}") for c in
                          comparisons([("ours", m) for m in TABLE1_METHODS if m != "ours"], res)]
    elif name == "table2":
        t = "nav-open-pick-nav-place"
        st.softmax_critic()
        res = {m: st.evaluate(t, m) for m in TABLE2_ROWS}
        cells = {m: task_cell(r) for m, r in res.items()}
        pairs = comparisons(TABLE2_PAIRS, res)
    elif name == "table3":
        for t in TASKS:
            sub = st.task_specific_agent(t)
            res = {"task-specific": st.evaluate(t, "ours", label="task-specific", policy_run_dir=sub),
                   "full": st.evaluate(t, "ours")}
            cells.update({(a, t): task_cell(r) for a, r in res.items()})
            pairs += [_labelled(c, t) for c in comparisons([("task-specific", "full")], res)]
    elif name == "table4":
        t = "nav-pick-nav-place"
        st.main_agent()
        st.bc_skills(t)
        st.skill_transformer(t)
        res = {m: st.evaluate(t, m, num_targets=5) for m in TABLE1_METHODS}
        cells = {(m, k): task_cell(r, k) for m, r in res.items() for k in range(5)}
        pairs = comparisons([("ours", m) for m in TABLE1_METHODS if m != "ours"],
                            {m: _at_target(r, 4) for m, r in res.items()})
    elif name == "returns-figure":
        return returns_figure(run_dir)
    elif name == "skills":
        from workbench.skills_table import run_skills

        return run_skills(run_dir, scale, device, progress, episodes=episodes)
    else:
        raise ValueError(f"unknown experiment {name!r}; expected one of {TABLES}")
    s = st.scale
    meta = {"seeds": s.seeds, "episodes": s.episodes, "num_candidates": s.num_candidates,
            "max_steps": dict(s.max_steps), "chained_max_steps": s.chained_max_steps}
    return write_table(run_dir, name, cells, scale, pairs, meta)


def _labelled(c, where: str):
    """A comparison whose method names say where it was made (task, split)."""
    from dataclasses import replace

    return replace(c, a=f"{c.a} ({where})", b=f"{c.b} ({where})")


def _at_target(results: dict, k: int) -> dict:
    """``results`` with success meaning "completed at least k + 1 chained targets" (for pairing)."""
    eps = [{**e, "success": int(e["targets_done"]) >= k + 1} for e in results["episodes"]]
    return {**results, "episodes": eps}


def demos_per_kind(episode_ids, labels: dict, kinds, max_demos: int) -> dict[str, list]:
    """The first ``max_demos`` episode ids of each behaviour kind (ascending ids)."""
    return {k: [e for e in sorted(episode_ids) if labels.get(e) == k][:max_demos] for k in kinds}


def returns_figure(run_dir: Path, max_demos: int = 3) -> Path:
    """Return targets along nav-to-place, nav-to-pick and place demos: iteration 0 (no in-sample
    planning) vs the last iteration (labels used only to pick which demos to plot: a diagnostic).
    PNG + CSV, each written to a temporary file and renamed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from workbench.data.demos import find_trajectory, load_behavior_labels
    from workbench.figures import save_figure
    from workbench.models.train_critic import finished_iterations, output_dir, read_returns, returns_path

    run_dir = Path(run_dir)
    out = output_dir(run_dir, "uncertainty")
    iters = finished_iterations(out)
    if len(iters) < 2:
        raise FileNotFoundError(f"{out}/returns: needs iteration 0 and a planning iteration (run train-critic)")
    labels = load_behavior_labels(find_trajectory(run_dir))
    _, first = read_returns(returns_path(out, iters[0]))
    _, last = read_returns(returns_path(out, iters[-1]))
    kinds = ("nav_to_place", "nav_to_pick", "place")
    chosen = demos_per_kind(last, labels, kinds, max_demos)
    fig, axes = plt.subplots(1, len(kinds), figsize=(4 * len(kinds), 3.2), sharey=True)
    d = run_dir / "tables"
    d.mkdir(parents=True, exist_ok=True)
    rows = [["episode", "behavior", "t", f"return_iter{iters[0]}", f"return_iter{iters[-1]}"]]
    for ax, k in zip(axes, kinds):
        for e in chosen[k]:
            ax.plot(first[e].t, first[e].returns, "--", color="0.6")
            ax.plot(last[e].t, last[e].returns, "-")
            rows += [[e, k, int(t), float(a), float(b)] for t, a, b in zip(last[e].t, first[e].returns, last[e].returns)]
        ax.set_title(f"{k} demos")
        ax.set_xlabel("decision step t")
    axes[0].set_ylabel("return target")
    fig.suptitle(f"dashed: iteration {iters[0]} (no in-sample planning), solid: iteration {iters[-1]}", y=1.03)
    (png,) = save_figure(fig, d, "returns_figure", formats=("png",), dpi=120)
    out_csv = io.StringIO()
    csv.writer(out_csv).writerows(rows)
    atomic_write_text(d / "returns_figure.csv", out_csv.getvalue())
    return png


def run_experiment(name: str, run_dir: Path | str, scale: str = "cpu", device: str = "cpu",
                   progress: bool = True, video: bool = False, episodes: int | None = None,
                   archive: Path | str | None = None, from_archive: bool = False) -> Path:
    if name not in TABLES:
        raise ValueError(f"unknown experiment {name!r}; expected one of {TABLES}")
    if scale not in SCALES:
        raise ValueError(f"scale must be one of {tuple(SCALES)}, got {scale!r}")
    Path(run_dir).mkdir(parents=True, exist_ok=True)
    if from_archive and name == "skills":
        raise ValueError("--from-archive writes tables 1-4 (and the figure, from the run folder); `skills` has no "
                         "archived cells")
    out = run_table(name, Path(run_dir), scale, device, progress, video, episodes,
                    None if archive is None else Path(archive), from_archive)
    if archive is not None:  # the table itself (and the figure) travel too
        from workbench.run_archive import archive_run

        archive_run(run_dir, archive)
    return out


__all__ = ["ArchivedStages", "SCALES", "Stages", "TABLES", "returns_figure", "run_experiment"]
