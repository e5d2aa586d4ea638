"""The paper's four tables and the return-propagation figure, end to end (collect, train, eval).

``run_experiment(name, run_dir, scale)`` runs what a table needs, skipping what the run folder
already holds (every stage resumes: collection shards, policy/critic checkpoints, per-episode
eval records), then writes ``<run>/tables/<name>.md`` (the paper's layout, ``mean ± std`` over
seeds, with the paper's numbers beside ours) and ``<run>/tables/<name>.csv``.

What each table needs (one main run folder; everything else lives inside it):

* table1: main run (6-mode demos, policy, uncertainty critic); BC skills per mode
  (``baselines/oracle-bc/<mode>``); full-task skill-labeled demos (``demos/full_task``) and one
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

Scales (evaluation part; ``SCALES``):

=======  =====  ========  =====================================  ========================
scale    seeds  episodes  step limit (nav-place / npnp / nopnp)  chained (5 targets)
=======  =====  ========  =====================================  ========================
smoke    2      1         900 / 1800 / 2700                      5000
cpu      3      2         900 / 1800 / 2700                      5000
paper    3      100       5000 / 5000 / 5000 (the paper's)       5000
=======  =====  ========  =====================================  ========================

The ``cpu`` scale is sized for about 3 hours of this 2-core machine for all four tables,
training included (estimates from the measured per-step costs on a quiet machine; the run
folder resumes every stage, so a longer budget just means running again):

* data: 50 demos per mode (300, ~100k samples; ~15-20 min with 2 workers) and 10 skill-labeled
  full-task demos per task (~7 min);
* training (13 models): the main policy 8,000 steps (~17 min at ~500 samples/s), two critics
  (~10-15 min each), 6 BC skills and 3 Skill Transformers at 2,000 steps (~4 min each), and
  the 3 task-specific agents (policy + critic each, ~25 min each): ~2 h;
  measured on runs/cpu (quiet, one job at a time): policy ~19 min, critic ~13 min, BC skills
  ~5 min each, full-task demos ~9 min, Skill Transformers 8-16 min each (longer than estimated),
  the softmax critic ~9 min; table1's 12 evaluation cells took 11 min, table2's 3 cells ~6 min,
  table4's 4 cells 6 min (failed learner episodes stop early only for oracle-BC). Tables 1, 2, 4
  came to ~2.5 h with the collection; table3's three task-specific agents (policy 19-22 min,
  critic 3-10 min, eval 1-2 min each) added ~1.5 h, so the whole cpu scale is ~4 h, over the
  ~3 h target;
* evaluation: 21 cells x 6 episodes. The chunk agents render only the C=2 observations before
  each decision (2 of 8 steps): ~25 ms a step for ours/single/random/softmax/oracle-bc, the
  Skill Transformer (acts and renders every step) ~60 ms a step but runs one seed
  (deterministic), the oracle expert ~5 ms. Worst case (every learned episode at its limit):
  table1 ~2,400 s, table2 ~1,200 s, table3 ~800 s, table4 ~2,250 s of one core, i.e. ~1 h
  with 2 eval workers; less when episodes succeed early.

Statistics at ``cpu`` scale: 3 seeds x 2 episodes = 6 episodes per cell, so a cell's success
rate is a binomial estimate with a 95 % Wilson interval of about +-35 percentage points near
50 % (3/6 -> [19 %, 81 %]; 6/6 -> [61 %, 100 %]; 0/6 -> [0 %, 39 %]); the std over seeds (of 2
episodes each) moves in steps of 50 %. Only gaps of more than ~50 points between methods are
resolvable at this scale: it shows that the pipeline works and where a method breaks, not
the paper's gaps (4-10 points), which need the ``paper`` scale (300 episodes per cell:
+-5.5 points near 50 %).
"""
from __future__ import annotations

import csv
import io
from dataclasses import dataclass, field
from pathlib import Path

from workbench.atomic import atomic_write_json, atomic_write_text
from workbench.evaluation import EvalSpec, format_rate, layouts_of_run
from workbench.vocabulary import TASKS

TABLES = ("table1", "table2", "table3", "table4", "returns-figure", "skills")
TASK_TITLES = {"nav-place": "Nav-Place", "nav-pick-nav-place": "Nav-Pick-Nav-Place",
               "nav-open-pick-nav-place": "Nav-Open-Pick-Nav-Place"}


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
    st_steps: int  # Skill Transformer training steps
    full_task_per_task: int | None  # full-task demos per task for the Skill Transformer (None: the collect preset)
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
                             bc_steps=60, bc_epochs=None, st_steps=60, full_task_per_task=2, num_candidates=4),
    "cpu": ExperimentScale(seeds=3, episodes=2, max_steps=dict(STEP_LIMITS), chained_max_steps=CHAINED_STEP_LIMIT,
                           bc_steps=None, bc_epochs="main", st_steps=2000, full_task_per_task=10, eval_workers=2),
    "paper": ExperimentScale(seeds=3, episodes=100, max_steps={t: 5000 for t in TASKS}, chained_max_steps=5000,
                             bc_steps=None, bc_epochs=None, st_steps=50_000, full_task_per_task=None),
}

#: The paper's numbers (Habitat 2.0), for the comparison columns: (mean, std).
PAPER = {
    "table1": {
        ("oracle-expert", "nav-place"): (100.0, 0.0), ("oracle-expert", "nav-pick-nav-place"): (95.7, 0.5),
        ("oracle-expert", "nav-open-pick-nav-place"): (93.0, 2.2),
        ("oracle-bc", "nav-place"): (97.0, 0.8), ("oracle-bc", "nav-pick-nav-place"): (80.3, 1.2),
        ("oracle-bc", "nav-open-pick-nav-place"): (70.0, 4.5),
        ("skill-transformer", "nav-place"): (91.0, 1.0), ("skill-transformer", "nav-pick-nav-place"): (65.6, 1.2),
        ("skill-transformer", "nav-open-pick-nav-place"): (58.5, 2.0),
        ("ours", "nav-place"): (89.3, 2.0), ("ours", "nav-pick-nav-place"): (75.3, 2.5),
        ("ours", "nav-open-pick-nav-place"): (68.5, 2.4),
    },
    "table2": {"single": (61.5, 2.4), "random": (62.0, 2.6), "softmax": (61.3, 1.7), "ours": (68.5, 2.3)},
    "table3": {("task-specific", "nav-place"): (87.5, 2.1), ("full", "nav-place"): (89.3, 2.0),
               ("task-specific", "nav-pick-nav-place"): (78.5, 2.1), ("full", "nav-pick-nav-place"): (76.3, 1.5),
               ("task-specific", "nav-open-pick-nav-place"): (69.5, 0.7),
               ("full", "nav-open-pick-nav-place"): (68.5, 2.3)},
    "table4": {"oracle-expert": [(95.6, 0.5), (88.0, 1.7), (78.0, 3.6), (68.6, 2.8), (62.0, 1.7)],
               "oracle-bc": [(80.5, 0.7), (69.5, 0.7), (61.0, 1.4), (49.0, 4.2), (42.0, 5.0)],
               "skill-transformer": [(65.0, 1.4), (23.5, 2.1), (8.0, 2.8), (2.0, 1.4), (0.5, 0.7)],
               "ours": [(76.0, 2.8), (62.5, 4.9), (50.5, 0.7), (43.5, 3.5), (32.0, 4.2)]},
}
ROW_TITLES = {"oracle-expert": ("Oracle Planner + Expert Skills", "Oracle plan + scripted expert skills"),
              "oracle-bc": ("Oracle Planner + BC Skills", "Oracle plan + BC skill policies"),
              "skill-transformer": ("ST", "Skill-labeled full-task demos"),
              "ours": ("Ours", "Unlabeled sub-task demos")}
TABLE2_ROWS = {"single": "Single candidate, no critic", "random": "Multiple candidates, random selection",
               "softmax": "Multiple candidates + softmax critic",
               "ours": "Multiple candidates + uncertainty-weighted critic (Ours)"}


# ------------------------------------------------------------------------------------ stages
class Stages:
    """Everything a table needs, each step skipped when the run folder already holds it."""

    def __init__(self, run_dir: Path, scale: str, device: str = "cpu", progress: bool = True, video: bool = False):
        self.run_dir, self.scale_name, self.device, self.progress = Path(run_dir), scale, device, progress
        self.video = video
        self.scale = SCALES[scale]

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
            if not policy_done(mode_dir):
                train_policy(mode_dir, self.scale_name, self.device, self.progress, **self._bc_steps(mode_dir))

    def _bc_steps(self, mode_dir: Path) -> dict:
        """The ``steps`` override of one BC skill (see :attr:`ExperimentScale.bc_epochs`)."""
        from workbench.models.policy_run import bc_steps_for_epochs, policy_epochs

        epochs = self.scale.bc_epochs
        if epochs is None:
            return {} if self.scale.bc_steps is None else {"steps": self.scale.bc_steps}
        if epochs == "main":
            epochs = policy_epochs(self.run_dir)
        return {"steps": bc_steps_for_epochs(mode_dir, float(epochs), self.scale_name)}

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
                                                                  skill_transformer_dir, train_skill_transformer)
        from workbench.models.checkpoint import latest_checkpoint

        out = skill_transformer_dir(self.run_dir, task)
        if out.exists() and latest_checkpoint(out) is not None:
            return
        path = self.full_task_demos()
        ids = [i for i, kind in load_behavior_labels(path).items() if kind == task]
        if not ids:
            raise ValueError(f"{path}: no full-task demos of {task}")
        episodes = load_episodes(path, episode_ids=ids)
        first = episodes[0].obs
        depth = {"depth_keys": ()} if "head_depth" not in first else {"depth_shape": tuple(first["head_depth"].shape[1:])}
        small = self.scale_name == "smoke"
        cfg = SkillTransformerConfig(**depth, steps=self.scale.st_steps,
                                     **(dict(d_model=32, num_heads=2, layers=1, cnn_channels=(8, 16), batch_size=16)
                                        if small else {}))
        train_skill_transformer(episodes, load_skill_labels(path, episodes), cfg, out, self.device, self.progress)

    def task_specific_agent(self, task: str) -> Path:
        from workbench.data.demos import find_trajectory, load_behavior_labels, load_episodes, write_episodes
        from workbench.stages import run_stages
        from workbench.scenes.tasks import TASK_MODES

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
        run_stages(sub, self.scale_name, self.device, "uncertainty", stages=("train-policy", "train-critic"),
                   progress=self.progress)
        return sub

    # -------------------------------------------------------------------------------- evals
    def evaluate(self, task: str, method: str, num_targets: int = 1, label: str | None = None,
                 policy_run_dir: Path | None = None) -> dict:
        from workbench.evaluation import evaluate_method

        s = self.scale
        max_steps = s.chained_max_steps if num_targets > 1 else s.max_steps[task]
        spec = EvalSpec(task=task, method=method, seeds=list(range(s.seeds)), episodes=s.episodes,
                        num_targets=num_targets, num_layouts=layouts_of_run(self.run_dir) or 4,
                        max_steps=max_steps, scale=self.scale_name, label=label)
        return evaluate_method(spec, self.run_dir, device=self.device, num_candidates=s.num_candidates,
                               progress=self.progress, policy_run_dir=policy_run_dir, video=self.video,
                               workers=s.eval_workers if self.device == "cpu" else 1)


# ------------------------------------------------------------------------------------ tables
def _cell(res: dict | None, k: int | None = None) -> tuple[float, float] | None:
    if res is None:
        return None
    if k is None:
        return res["success_rate_mean"], res["success_rate_std"]
    return res["targets_rate_mean"][k], res["targets_rate_std"][k]


def _fmt(cell) -> str:
    return "--" if cell is None else format_rate(*cell)


def table_markdown(name: str, cells: dict, scale: str, note: str = "") -> str:
    """The paper's layout for ``name`` from ``cells`` (key -> (mean, std) or None), ours then the paper's."""
    out = io.StringIO()
    paper = PAPER.get(name, {})
    w = out.write
    if name == "table1":
        w("| Method | Coordination / Supervision | " + " | ".join(TASK_TITLES[t] for t in TASKS) + " |\n")
        w("|---|---|---|---|---|\n")
        for section, methods in (("Privileged explicit-skill systems", ("oracle-expert", "oracle-bc")),
                                 ("Task-specific full-task imitation", ("skill-transformer",)),
                                 ("Implicit behavior coordination", ("ours",))):
            w(f"| *{section}* | | | | |\n")
            for m in methods:
                if m == "skill-transformer":
                    for t in TASKS:
                        vals = [_fmt(cells.get((m, u))) if u == t else "--" for u in TASKS]
                        w(f"| ST<sub>{TASK_TITLES[t]}</sub> | {ROW_TITLES[m][1]} | " + " | ".join(vals) + " |\n")
                else:
                    w(f"| {ROW_TITLES[m][0]} | {ROW_TITLES[m][1]} | "
                      + " | ".join(_fmt(cells.get((m, t))) for t in TASKS) + " |\n")
        w("\nPaper (Habitat 2.0; the oracle row is Oracle Planner + RL Skills):\n\n")
        w("| Method | " + " | ".join(TASK_TITLES[t] for t in TASKS) + " |\n|---|---|---|---|\n")
        for m in ("oracle-expert", "oracle-bc", "skill-transformer", "ours"):
            w(f"| {ROW_TITLES[m][0]} | " + " | ".join(_fmt(paper.get((m, t))) for t in TASKS) + " |\n")
    elif name == "table2":
        w("| Variant | Success Rate (%) | Paper |\n|---|---|---|\n")
        for m, title in TABLE2_ROWS.items():
            w(f"| {title} | {_fmt(cells.get(m))} | {_fmt(paper.get(m))} |\n")
    elif name == "table3":
        from workbench.scenes.tasks import TASK_MODES

        w("| Task | Required Behavior Modes | Task-Specific Agent | Full-Repertoire Agent | Paper (task-specific / full) |\n")
        w("|---|---|---|---|---|\n")
        for t in TASKS:
            w(f"| {TASK_TITLES[t]} | {len(TASK_MODES[t])} | {_fmt(cells.get(('task-specific', t)))} | "
              f"{_fmt(cells.get(('full', t)))} | {_fmt(paper.get(('task-specific', t)))} / "
              f"{_fmt(paper.get(('full', t)))} |\n")
    elif name == "table4":
        w("| Method | " + " | ".join(f"{k} Target{'s' if k > 1 else ''}" for k in range(1, 6)) + " |\n")
        w("|---|---|---|---|---|---|\n")
        for m in ("oracle-expert", "oracle-bc", "skill-transformer", "ours"):
            title = ROW_TITLES[m][0] + ("<sub>Nav-Pick-Nav-Place</sub>" if m == "skill-transformer" else "")
            w(f"| {title} | " + " | ".join(_fmt(cells.get((m, k))) for k in range(5)) + " |\n")
        w("\nPaper:\n\n| Method | 1 | 2 | 3 | 4 | 5 |\n|---|---|---|---|---|---|\n")
        for m in ("oracle-expert", "oracle-bc", "skill-transformer", "ours"):
            w(f"| {ROW_TITLES[m][0]} | " + " | ".join(_fmt(c) for c in paper[m]) + " |\n")
    else:
        raise ValueError(f"unknown table {name!r}")
    w(f"\nSuccess rate (%), mean ± std over seeds; scale `{scale}`. {note}\n")
    return out.getvalue()


def table_csv(name: str, cells: dict, meta: dict | None = None) -> str:
    out = io.StringIO()
    wr = csv.writer(out)
    wr.writerow(["table", "row", "column", "mean", "std", "seeds", "episodes_per_seed"])
    meta = meta or {}
    for key, cell in cells.items():
        row, col = key if isinstance(key, tuple) else (key, "success")
        m = meta.get(key, {})
        wr.writerow([name, row, col, "" if cell is None else f"{cell[0]:.2f}", "" if cell is None else f"{cell[1]:.2f}",
                     m.get("seeds", ""), m.get("episodes", "")])
    return out.getvalue()


def write_table(run_dir: Path, name: str, cells: dict, scale: str, meta: dict | None = None, note: str = "") -> Path:
    d = Path(run_dir) / "tables"
    md = d / f"{name}.md"
    atomic_write_text(md, table_markdown(name, cells, scale, note))
    atomic_write_text(d / f"{name}.csv", table_csv(name, cells, meta))
    atomic_write_json(d / f"{name}.json", {"cells": [[list(k) if isinstance(k, tuple) else k, v]
                                                     for k, v in cells.items()], "meta": {str(k): v for k, v in (meta or {}).items()}})
    return md


def _meta(res: dict) -> dict:
    return {"seeds": len(res["seeds"]), "episodes": res["episodes_per_seed"], "max_steps": res["max_steps"]}


def run_table(name: str, run_dir: Path, scale: str, device: str = "cpu", progress: bool = True,
              video: bool = False, episodes: int | None = None) -> Path:
    st = Stages(run_dir, scale, device, progress, video)
    cells, meta = {}, {}

    def put(key, res, k=None):
        cells[key] = _cell(res, k)
        meta[key] = _meta(res)

    if name == "table1":
        st.main_agent()
        for t in TASKS:
            st.bc_skills(t)
            st.skill_transformer(t)
        for t in TASKS:
            for m in ("oracle-expert", "oracle-bc", "skill-transformer", "ours"):
                put((m, t), st.evaluate(t, m))
    elif name == "table2":
        t = "nav-open-pick-nav-place"
        st.softmax_critic()
        for m in ("single", "random", "softmax", "ours"):
            put(m, st.evaluate(t, m))
    elif name == "table3":
        for t in TASKS:
            sub = st.task_specific_agent(t)
            put(("task-specific", t), st.evaluate(t, "ours", label="task-specific", policy_run_dir=sub))
            put(("full", t), st.evaluate(t, "ours"))
    elif name == "table4":
        t = "nav-pick-nav-place"
        st.main_agent()
        st.bc_skills(t)
        st.skill_transformer(t)
        for m in ("oracle-expert", "oracle-bc", "skill-transformer", "ours"):
            res = st.evaluate(t, m, num_targets=5)
            for k in range(5):
                put((m, k), res, k)
    elif name == "returns-figure":
        return returns_figure(run_dir)
    elif name == "skills":
        from workbench.skills_table import run_skills

        return run_skills(run_dir, scale, device, progress, episodes=episodes)
    else:
        raise ValueError(f"unknown experiment {name!r}; expected one of {TABLES}")
    return write_table(run_dir, name, cells, scale, meta)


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
                   progress: bool = True, video: bool = False, episodes: int | None = None) -> Path:
    if name not in TABLES:
        raise ValueError(f"unknown experiment {name!r}; expected one of {TABLES}")
    if scale not in SCALES:
        raise ValueError(f"scale must be one of {tuple(SCALES)}, got {scale!r}")
    Path(run_dir).mkdir(parents=True, exist_ok=True)
    return run_table(name, Path(run_dir), scale, device, progress, video, episodes)


__all__ = ["PAPER", "SCALES", "Stages", "TABLES", "returns_figure", "run_experiment", "table_csv", "table_markdown",
           "write_table"]
