"""Per-decision trace of `single` on a full task (the new run), with 16 extra policy samples per decision."""
import sys, numpy as np, torch
from pathlib import Path
from workbench.runners.actors import ActorOptions, build_actor
from workbench.scenes.make import make_env
from workbench.evaluation import EvalSpec
task, j, run = sys.argv[1], int(sys.argv[2]), Path(sys.argv[3])
every = int(sys.argv[4]) if len(sys.argv) > 4 else 3
torch.set_num_threads(1)
spec = EvalSpec(task=task, method="single", seeds=[0], episodes=50, num_layouts=12, max_steps=900)
actor = build_actor("single", run, task, ActorOptions(num_candidates=1))
lay, es = spec.episode(j)
env = make_env(task, layout_seed=lay, obs_mode="state_dict")
obs, info = env.reset(seed=es, options={"layout_seed": lay})
actor.reset(env, obs, 0)
u = env.unwrapped; ag = actor.agent
last = None; n = 0
for step in range(900):
    a = actor.act(env, obs)
    d = ag.last_decision
    if d is not last:
        last = d; n += 1
        if n % every == 0:
            ctx = ag._torch_context(d.context)
            c16 = ag.policy.sample(ctx, num_samples=16).detach().numpy()[0]
            arm16 = np.abs(c16[:, :, 2:9]).mean(axis=(1, 2))
            b = u.base_pose(); g = u.place_stand_pose()
            print(f"t{step:4d} dxy {np.linalg.norm(b[:2]-g[:2]):.2f} dyaw {abs((b[2]-g[2]+np.pi)%(2*np.pi)-np.pi):.2f} "
                  f"hold {int(u.is_holding())} arm0 {np.abs(d.chunk[:, 2:9]).mean():.3f} arm16 max {arm16.max():.3f} "
                  f"n>0.1 {(arm16 > 0.1).sum():2d} base0 {np.abs(d.chunk[:, :2]).mean():.3f} obj z {u.object_world()[2]:.2f}")
    obs, r, term, trunc, info = env.step(np.asarray(a, np.float32))
    if bool(info["success"]):
        print("success at", step); break
