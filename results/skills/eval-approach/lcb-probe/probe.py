"""ours on open_drawer eval episodes with a pessimistic pick: argmax of mean - kappa * std of M MC-dropout Q."""
import sys, time, numpy as np, torch
torch.set_num_threads(1)
from workbench.runners.actors import build_actor, ActorOptions
from workbench.runners.agent import Decision
from workbench.scenes.make import make_env
run, kappa, passes = sys.argv[1], float(sys.argv[2]), int(sys.argv[3])
mode = sys.argv[4] if len(sys.argv) > 4 else "open_drawer"
eps = range(int(sys.argv[5]) if len(sys.argv) > 5 else 20)
actor = build_actor("ours", run, mode, ActorOptions())
ag = actor.agent
def _select(context, obs, candidates, selector):
    with torch.no_grad():
        q, qmc = ag.critic.scores(obs, candidates, passes=passes)
        s = qmc.mean(0) - kappa * qmc.std(0)
    return Decision(context=context, candidates=candidates[0].cpu().numpy().astype(np.float32),
                    scores=q[0].cpu().numpy(), chosen=int(s[0].argmax()), selector="lcb")
ag._select = _select
env = None
wins = 0
for j in eps:
    t0 = time.time()
    env = env or make_env(mode, layout_seed=j % 46, obs_mode="state_dict")
    obs, info = env.reset(seed=100000000 + j, options={"layout_seed": j % 46})
    actor.reset(env, obs, 0)
    ok = False
    for step in range(1200):
        obs, r, term, trunc, info = env.step(np.asarray(actor.act(env, obs), np.float32))
        if bool(info["success"]):
            ok = True; break
    wins += ok
    print(j, ok, step, env.unwrapped.failure_reason(False) if not ok else "", f"{time.time()-t0:.0f}s", flush=True)
print("successes", wins, "of", len(eps))
