import sys, numpy as np, torch
from pathlib import Path
from workbench.runners.actors import ActorOptions, build_actor
from workbench.scenes.make import make_env
from workbench.scenes.tasks import ARM_TUCKED
torch.set_num_threads(1)
run = Path(sys.argv[1])
actor = build_actor("single", run, "nav-place", ActorOptions(num_candidates=1)); ag = actor.agent
def arm(ctx):
    c = ag.policy.sample(ag._torch_context(ctx), num_samples=16).detach().numpy()[0]
    return float(np.abs(c[:, :, 2:9]).mean())
z = np.zeros(10, np.float32); z[9] = -1.0
P, N = [], []
for s in range(6):
    lay = s % 12
    e1 = make_env("place", layout_seed=lay, obs_mode="state_dict")
    o, _ = e1.reset(seed=100000000 + s, options={"layout_seed": lay}); actor.reset(e1, o, 0)
    P.append(ag.current_context()); pa = arm(P[-1])
    e2 = make_env("nav-place", layout_seed=lay, obs_mode="state_dict")
    o, _ = e2.reset(seed=100000000 + s, options={"layout_seed": lay}); u = e2.unwrapped
    u.set_robot(u.place_stand_pose(), ARM_TUCKED, gripper=u.agent.robot.get_qpos()[0, -1].item()); u.hold_object()
    o, *_ = e2.step(z); actor.reset(e2, o, 0)
    N.append(ag.current_context()); na = arm(N[-1])
    print(s, "place start", round(pa, 3), "nav-place at stand", round(na, 3), "hold", u.is_holding())
    e1.close(); e2.close()
keys = list(ag.policy.config.state_keys)
for k in keys:
    a = np.mean([arm({**n, k: p[k]}) for n, p in zip(N, P)])
    b = np.mean([arm({**p, k: n[k]}) for n, p in zip(N, P)])
    dif = np.mean([np.abs(n[k][-1] - p[k][-1]).max() for n, p in zip(N, P)])
    print(f"{k:18s} nav<-place {a:.3f} place<-nav {b:.3f} mean max|diff| {dif:.3f}")
