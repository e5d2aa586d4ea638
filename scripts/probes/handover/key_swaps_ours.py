import numpy as np, torch
from pathlib import Path
from workbench.runners.actors import ActorOptions, build_actor
from workbench.scenes.make import make_env
from workbench.scenes.tasks import ARM_TUCKED
torch.set_num_threads(2)
run = Path("runs/skills-pfdaxis")
actor = build_actor("ours", run, "place", ActorOptions(num_candidates=16))
ag = actor.agent
def arm(ctx):
    d = ag.decide(ctx)
    return float(np.abs(d.candidates[:, :, 2:9]).mean())
ctxs = {}
for task in ("place", "nav-place"):
    env = make_env(task, layout_seed=0, obs_mode="state_dict")
    o, _ = env.reset(seed=100000000, options={"layout_seed": 0})
    u = env.unwrapped
    actor.reset(env, o, 0)
    if task == "nav-place":
        a = actor.act(env, o)
        u.set_robot(u.place_stand_pose(), ARM_TUCKED); u.hold_object()
        z = np.zeros(10, np.float32); z[9] = a[9]
        o, *_ = env.step(z)
        print("hold", u.is_holding(), "gripper cmd", a[9])
        actor.reset(env, o, 0)
    ctxs[task] = ag.current_context()
P, N = ctxs["place"], ctxs["nav-place"]
print("place", arm(P), "nav-place at stand pose", arm(N))
keys = [k for k in P if k in ag.policy.config.state_keys]
print("policy keys", keys)
for k in keys:
    print(f"nav-place with place's {k:18s}: {arm({**N, k: P[k]}):.3f}   place with nav-place's: {arm({**P, k: N[k]}):.3f}",
          np.round(N[k][-1], 2).tolist()[:6], np.round(P[k][-1], 2).tolist()[:6])
