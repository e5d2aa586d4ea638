"""open_drawer eval episodes: hand-handle distance and arm speed when the executed gripper first closes.
With --targets (after the starts), the line before each close gives the base-frame handle, object and
tcp and the yaw off the drawer axis instead of the yaw and pick_goal (results/skills, tenth run)."""
import sys, numpy as np, torch
torch.set_num_threads(1)
from workbench.runners.actors import build_actor, ActorOptions
from workbench.scenes.make import make_env
targets = "--targets" in sys.argv
args = [a for a in sys.argv if a != "--targets"]
run, method = args[1], args[2]
for j in map(int, args[3:]):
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
            from workbench.scenes.experts.drawer import drawer_axis_yaw
            yerr = float(wrap_angle(drawer_axis_yaw(env) - u.base_pose()[2]))
            if targets:
                hp, op, tp = (obs[k][0].numpy() for k in ("handle_pos", "object_pos", "tcp_pos"))
                print(j, "CLOSE handle %s object %s tcp %s yaw %.4f" % (np.round(hp, 3).tolist(), np.round(op, 3).tolist(),
                                                                      np.round(tp, 3).tolist(), yerr))
            else:
                print(j, "yaw err %.4f rad, pick_goal %s" % (yerr, np.round(obs["pick_goal"][0].numpy(), 4).tolist()))
            out = (step, d, min(dists), np.round(obs["handle_rel_tcp"][0].numpy(), 3).tolist(), u.holding_handle())
        obs, r, term, trunc, info = env.step(np.asarray(a, np.float32))
        if out is not None and step > out[0] + 3:
            out = out + (u.holding_handle(),); break
    if out is None: print(j, "no close in 400 steps, min dist %.3f" % min(dists)); env.close(); continue
    print(j, "first close step %d at %.3f m (min so far %.3f) rel %s held-before %s held-after %s" % (out[0], out[1], out[2], out[3], out[4], out[5] if len(out) > 5 else None), flush=True)
    env.close()
