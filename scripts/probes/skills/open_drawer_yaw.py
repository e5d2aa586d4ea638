import sys, numpy as np, torch
torch.set_num_threads(1)
from workbench.runners.actors import build_actor, ActorOptions
from workbench.scenes.make import make_env
from workbench.action_spec import wrap_angle
run, method, j, t1 = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
actor = build_actor(method, run, "open_drawer", ActorOptions())
env = make_env("open_drawer", layout_seed=j % 46, obs_mode="state_dict")
obs, info = env.reset(seed=100000000 + j, options={"layout_seed": j % 46})
actor.reset(env, obs, 0)
u = env.unwrapped
for step in range(t1):
    a = actor.act(env, obs)
    if step % 4 == 0:
        yerr = float(wrap_angle(u.layout.cabinet.yaw + np.pi - u.base_pose()[2]))
        print(f"{step} yaw_err {yerr:+.4f} v {a[0]:+.3f} om {a[1]:+.3f} arm|a| {np.abs(a[2:9]).sum():.2f} d {np.linalg.norm(obs['handle_rel_tcp'][0].numpy()):.3f}")
    obs, r, term, trunc, info = env.step(np.asarray(a, np.float32))
