import sys, numpy as np, torch
from pathlib import Path
from workbench.runners.actors import ActorOptions, build_actor
from workbench.scenes.make import make_env
from workbench.evaluation import EvalSpec
torch.set_num_threads(1)
run = Path(sys.argv[1]); stop = int(sys.argv[2])
actor = build_actor("single", run, "nav-place", ActorOptions(num_candidates=1))
ag = actor.agent
def arm(ctx):
    c = ag.policy.sample(ag._torch_context(ctx), num_samples=16).detach().numpy()[0]
    return float(np.abs(c[:, :, 2:9]).mean())
env = make_env("place", layout_seed=0, obs_mode="state_dict")
o, _ = env.reset(seed=100000000, options={"layout_seed": 0}); actor.reset(env, o, 0)
P = ag.current_context()
env2 = make_env("nav-place", layout_seed=0, obs_mode="state_dict")
o, _ = env2.reset(seed=100000000, options={"layout_seed": 0}); actor.reset(env2, o, 0)
for _ in range(stop):
    a = actor.act(env2, o); o, *_ = env2.step(np.asarray(a, np.float32))
N = ag.current_context()
print("place start", arm(P), "nav-place end", arm(N))
keys = list(ag.policy.config.state_keys)
for k in keys:
    print(f"{k:18s} end<-start {arm({**N, k: P[k]}):.3f}  start<-end {arm({**P, k: N[k]}):.3f}",
          np.round(N[k][-1], 2).tolist()[:7], np.round(P[k][-1], 2).tolist()[:7])
still = {k: np.stack([v[-1], v[-1]]) for k, v in N.items()}
print("end, still context", arm(still))
group = ["arm_qpos", "tcp_pos", "object_pos", "object_rel_tcp", "target_rel_object", "target_rel_tcp", "handle_rel_tcp"]
print("end with the start's arm-derived keys", arm({**N, **{k: P[k] for k in group}}))
print("end with the start's arm-derived keys + base_scan", arm({**N, **{k: P[k] for k in group + ["base_scan"]}}))
print("start with the end's arm-derived keys", arm({**P, **{k: N[k] for k in group}}))
from workbench.scenes.tasks import ARM_TUCKED
u = env2.unwrapped
print("arm error at the end", np.round(u.arm_qpos() - ARM_TUCKED, 3))
for trial in range(2):
    b = u.base_pose()
    u.set_robot(b, ARM_TUCKED, gripper=u.agent.robot.get_qpos()[0, -1].item()); u.hold_object()
    z = np.zeros(10, np.float32); z[9] = -1.0
    o, *_ = env2.step(z)
    actor.reset(env2, o, 0)
    print("same scene, arm re-tucked, fresh context: hold", u.is_holding(), "arm", arm(ag.current_context()))
    g = u.place_stand_pose()
    u.set_robot(g, ARM_TUCKED, gripper=u.agent.robot.get_qpos()[0, -1].item()); u.hold_object()
    o, *_ = env2.step(z); actor.reset(env2, o, 0)
    print("same scene, exact stand pose + tuck: hold", u.is_holding(), "arm", arm(ag.current_context()))
