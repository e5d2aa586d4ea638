"""At the final context of 100 nav_to_place demos and the first next context of 100 place demos, the
critic's Q with each side's own cached policy candidates and with the other side's: tells whether the
value lost at the nav_to_place -> place hop is in the states or in the candidates (a diagnostic: it
reads the demos' hidden labels). Also the candidates' mean |base| and |arm| commands, and the
observation keys whose means differ by more than 0.5 std between the two sets.

    .venv/bin/python scripts/probes/critic/hop_cross.py --run-dir RUN

Needs what critic_run.py says (demos and an uncertainty critic with its candidates cached). Made
results/skills/superseded/eval-eleventh/probes/hop_cross_gamma999_iter5.txt (results/skills/README.md,
eleventh run: ``--run-dir runs/skills-critic999``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).parent))  # the sibling critic_run.py
from critic_run import load_critic_run  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run-dir", type=Path, required=True)
    ap.add_argument("--critic-dir", type=Path, default=None, help="critic folder (default: RUN/critic-uncertainty)")
    args = ap.parse_args()
    r = load_critic_run(args.run_dir, args.critic_dir, threads=2)
    critic, eps, lab, ctx = r.critic, r.episodes, r.labels, r.contexts
    navend = {e: u for e, u in r.final_contexts().items() if lab[eps[e].episode_id] == "nav_to_place"}
    plfirst = {}
    for u, (e, t) in enumerate(zip(ctx.episode, ctx.t_end)):
        if lab[eps[e].episode_id] == "place" and (e not in plfirst or t < ctx.t_end[plfirst[e]]):
            plfirst[e] = u
    a = np.array(list(navend.values()))[:100]
    b = np.array(list(plfirst.values()))[:100]
    n = min(len(a), len(b))
    a, b = a[:n], b[:n]
    oa, ob, ca, cb = r.obs(a), r.obs(b), r.cands(a), r.cands(b)
    with torch.no_grad():
        print("Q(nav-end obs, nav-end cands) %.3f" % critic(oa, ca).mean())
        print("Q(nav-end obs, place cands)   %.3f" % critic(oa, cb).mean())
        print("Q(place obs, nav-end cands)   %.3f" % critic(ob, ca).mean())
        print("Q(place obs, place cands)     %.3f" % critic(ob, cb).mean())
    print("t_end place first ctx", np.unique(ctx.t_end[b])[:5])
    # the candidates themselves: base v, omega and arm motion per chunk
    for name, c in (("nav-end", ca), ("place", cb)):
        print(
            name,
            "cands |v| %.3f |omega| %.3f |arm| %.3f grip %.2f"
            % (c[..., 0].abs().mean(), c[..., 1].abs().mean(), c[..., 2:9].abs().mean(), c[..., 9].mean()),
        )
    for k in r.obs_keys:
        x = oa[k].reshape(n, -1).numpy()
        y = ob[k].reshape(n, -1).numpy()
        sd = np.concatenate([x, y]).std(0) + 1e-6
        d = np.abs(x.mean(0) - y.mean(0)) / sd
        if d.max() > 0.5:
            print("obs differ:", k, d.round(2)[:8])


if __name__ == "__main__":
    main()
