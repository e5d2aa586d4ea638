"""Probe (not the workbench's rule): the critic overrides the policy's own sample only where it is
confident. Put this folder first on PYTHONPATH and every process, eval workers included, runs
``select_candidate`` with the gate: with the MC-dropout Q of the K candidates (mean m_i, std s_i),
candidate 0 (a plain policy sample, what `single` executes) is kept unless the best lower bound
m_i - p s_i exceeds candidate 0's upper bound m_0 + p s_0 (p: the agent's pessimism, 1 by default).

    PYTHONPATH=results/skills/eval-eleventh/probes/gated .venv/bin/workbench eval ... --method ours --name ours-gated

Kept as the record of how the `ours-gated` cells ran; ``workbench.models.planning.select_candidate``
now applies the same rule (identical picks), so plain `--method ours` is what to run.
"""
import torch

import workbench.models.planning as planning

_select = planning.select_candidate


@torch.no_grad()
def gated_select(critic, obs, candidates, selector="max", generator=None, pessimism=0.0):
    if critic is None or selector in ("random", "single") or pessimism <= 0:
        return _select(critic, obs, candidates, selector=selector, generator=generator, pessimism=pessimism)
    seed = int(torch.randint(2**62, (1,), generator=generator, device=generator.device if generator is not None
                             else "cpu"))
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        _, q_mc = critic.scores(obs, candidates, passes=critic.config.mc_passes)
    m, s = q_mc.mean(0), q_mc.std(0, unbiased=True)
    low, high = m - pessimism * s, m + pessimism * s
    best = low.argmax(-1)
    confident = low.gather(-1, best[:, None])[:, 0] > high[:, 0]
    index = torch.where(confident, best, torch.zeros_like(best))
    return index, low


planning.select_candidate = gated_select
