"""open_drawer eval episodes: at the first executed close, the base-frame handle, object and tcp and the yaw off the drawer axis.
Usage: .venv/bin/python results/skills/eval-tenth/probes/close_targets.py RUN single START [START ...]"""
import sys, numpy as np, torch
torch.set_num_threads(1)
from workbench.runners.actors import build_actor, ActorOptions
from workbench.scenes.make import make_env
run, method = sys.argv[1], sys.argv[2]
for j in map(int, sys.argv[3:]):
    actor = build_actor(method, run, "open_drawer", ActorOptions())
    env = make_env("open_drawer", layout_seed=j % 46, obs_mode="state_dict")
    obs, info = env.reset(seed=100000000 + j, options={"layout_seed": j % 46})
    actor.reset(env, obs, 0)
    u = env.unwrapped; dists = []; out = None
    for step in range(400):
        a = actor.act(env, obs)
        d = float(np.linalg.norm(obs["handle_rel_tcp"][0].numpy())); dists.append(d)
        if a[9] < 0 and out is None:
            from workbench.action_spec import wrap_angle
            yerr = float(wrap_angle(u.layout.cabinet.yaw + np.pi - u.base_pose()[2]))
            hp = obs["handle_pos"][0].numpy(); op = obs["object_pos"][0].numpy(); tp = obs["tcp_pos"][0].numpy(); print(j, "CLOSE handle %s object %s tcp %s yaw %.4f" % (np.round(hp, 3).tolist(), np.round(op, 3).tolist(), np.round(tp, 3).tolist(), yerr))
            out = (step, d, min(dists), np.round(obs["handle_rel_tcp"][0].numpy(), 3).tolist(), u.holding_handle())
        obs, r, term, trunc, info = env.step(np.asarray(a, np.float32))
        if out is not None and step > out[0] + 3:
            out = out + (u.holding_handle(),); break
    if out is None: print(j, "no close in 400 steps, min dist %.3f" % min(dists)); env.close(); continue
    print(j, "first close step %d at %.3f m (min so far %.3f) rel %s held-before %s held-after %s" % (out[0], out[1], out[2], out[3], out[4], out[5] if len(out) > 5 else None), flush=True)
    env.close()
