"""Does sampling the policy closer to its mode tighten the place? Noise scale and integration steps.

The place skill releases the object 4.2 cm (median) from the target from its own sub-task starts,
against the demos' 0.3 cm (``consensus_pick.py --task place``), so the longest task's place fails
on the tail of that error. A flow-matching sample starts from Gaussian noise; starting from noise
scaled by ``--noise-scale`` < 1 moves the sample toward the flow's mode (the ODE from x0 = 0 is the
most likely chunk's path), and more ``--steps`` integrate the flow more finely. This probe runs the
policy's own sample (K = 1) in the place sub-task (or a task: ``--task``) of the development block
under each setting and records the release error, as ``consensus_pick.py`` does.

    .venv/bin/python scripts/probes/critic/place_sampling.py --run-dir runs/verify --out runs/sampling --noise-scale 0.5
    .venv/bin/python scripts/probes/critic/consensus_pick.py --out runs/sampling/place_s0.5_n10 --summary

Needs the committed agent (``workbench restore --archive results/cpu/tables-cpu3-so-far --run-dir
runs/verify``). Episode j: training house j % 47, seed 200,000,000 + j (never the tables'). One
JSON an episode under ``--out/<task>_s<scale>_n<steps>``; a killed run resumes. Results:
results/cpu/critic/README.md.
"""

from __future__ import annotations

import argparse
import sys
import types
from pathlib import Path

import torch

from workbench.models.policy import model as policy_model
from workbench.scenes.make import make_env
from workbench.system.atomic import atomic_write_json

sys.path.insert(0, str(Path(__file__).parent))  # the sibling probes
from consensus_pick import MAX_STEPS, run_episode  # noqa: E402
from place_branches import add_episode_arguments, load_policy_or_exit, pending_episodes  # noqa: E402


def scale_sampling_noise(scale: float) -> None:
    """Make the policy module's ``torch.randn`` (the flow's x0) return noise times ``scale``; every
    other use of torch is the real module."""
    proxy = types.ModuleType("torch_scaled_noise")
    proxy.__dict__.update({k: getattr(torch, k) for k in dir(torch) if not k.startswith("__")})
    proxy.randn = lambda *a, **kw: torch.randn(*a, **kw) * scale
    policy_model.torch = proxy


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_episode_arguments(ap, "runs/sampling")
    ap.add_argument("--task", choices=tuple(MAX_STEPS), default="place")
    ap.add_argument("--noise-scale", type=float, default=1.0, help="x0 = scale * N(0, I)")
    ap.add_argument("--steps", type=int, default=None, help="integration steps (default: the policy's)")
    a = ap.parse_args()
    policy = load_policy_or_exit(a.run_dir)
    if a.steps is not None:
        policy.config.integration_steps = a.steps
    scale_sampling_noise(a.noise_scale)
    out = a.out / f"{a.task}_s{a.noise_scale:g}_n{policy.config.integration_steps}"
    env = make_env(a.task, obs_mode="state_dict")
    for j, path in pending_episodes(a, out):
        rec = run_episode(env, policy, j, a.k, "single", MAX_STEPS[a.task])
        rec.update(task=a.task, noise_scale=a.noise_scale, integration_steps=policy.config.integration_steps)
        atomic_write_json(path, rec)
        print(
            f"ep {j}: {'ok' if rec['success'] else 'FAIL'} release {rec['release_xy']} ({rec['wall_s']} s)", flush=True
        )


if __name__ == "__main__":
    main()
