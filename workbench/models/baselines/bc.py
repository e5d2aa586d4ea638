"""Training data of the oracle-BC baseline: one BC skill per behaviour mode.

A BC skill is the method's own :class:`~workbench.models.policy.FlowMatchingPolicy`, trained
by ``train-policy`` on one mode's demonstrations only. The behaviour labels are read here and
only here, to split the demos. Each skill reads its inputs on the main policy's scale
(``train-policy --normalization-from <run>``): statistics fitted on one mode alone made a key
that mode holds nearly constant explode at a hand-over
(:func:`workbench.models.policy_run.normalizer_state_of`; evidence: docs/findings.md,
"The BC skills read the main policy's scale"). The oracle plan
that runs the skills is :class:`workbench.runners.oracle.OracleBCActor`.

Layout: ``<run>/baselines/oracle-bc/<mode>/`` is a run folder (``demos/``, ``policy/``).
"""

from __future__ import annotations

from pathlib import Path


def bc_skill_dir(run_dir: Path | str, mode: str) -> Path:
    from workbench.vocabulary import RunPaths

    return RunPaths(run_dir).oracle_bc(mode)


# ------------------------------------------------------------------------------------ training
def split_demos_by_mode(run_dir: Path | str, modes: list[str] | None = None) -> dict[str, Path]:
    """Write one trajectory file per behaviour mode under ``<run>/baselines/oracle-bc/<mode>/demos``
    (reads the hidden labels: baselines only). Existing files are kept (resume)."""
    from workbench.data.demos import find_trajectory, load_behavior_labels, load_episodes, write_episodes

    src = find_trajectory(run_dir)
    labels = load_behavior_labels(src)
    wanted = modes or sorted(set(labels.values()))
    out = {}
    for mode in wanted:
        dst = bc_skill_dir(run_dir, mode) / "demos" / src.name
        out[mode] = dst.parent.parent
        if dst.exists():
            continue
        ids = [i for i, m in labels.items() if m == mode]
        if not ids:
            raise ValueError(f"{src}: no demonstrations labelled {mode!r}")
        write_episodes(
            dst, load_episodes(src, episode_ids=ids), [mode] * len(ids), env_info={"source": str(src), "behavior": mode}
        )
    return out


__all__ = ["bc_skill_dir", "split_demos_by_mode"]
