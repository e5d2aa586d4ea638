"""How much one standardisation over six modes squeezes what one mode varies in: per state
dimension, std over all demos / std over one mode's demos, after the log map at three scales.
Usage: .venv/bin/python results/skills/eval-tenth/probes/mode_spread.py runs/skills-hold"""
import numpy as np, sys
from workbench.data.demos import find_trajectory, load_episodes, load_behavior_labels
from workbench.models.normalization import fit_normalization
from workbench.obs_spec import INPUT_SETS, STATE_DIMS
run = sys.argv[1]
p = find_trajectory(run); eps = load_episodes(p, None); labels = load_behavior_labels(p)
keys = INPUT_SETS["state+scan"][0]
names = [f"{k}[{i}]" for k in keys for i in range(STATE_DIMS[k])]
watch = ["pick_goal[2]","handle_pos[0]","handle_pos[1]","handle_rel_tcp[0]","handle_rel_tcp[1]","handle_rel_tcp[2]","place_goal[2]","place_goal[0]","place_goal[1]","target_rel_tcp[0]","target_rel_tcp[1]","object_rel_tcp[0]","object_rel_tcp[1]", "target_pos[0]", "target_pos[1]"]
idx = [names.index(w) for w in watch]
for s in [0.1, 0.03, 0.01]:
    kw = dict(depth_keys=(), state_keys=keys, position_log_m=s, log_angles=True)
    a = fit_normalization(eps, **kw)
    print("scale", s)
    for mode in ["open_drawer", "place", "pick"]:
        o = fit_normalization([e for e in eps if labels[e.episode_id] == mode], **kw)
        r = a.state_scale / o.state_scale
        print("  ", mode, " ".join(f"{w}:{r[j]:.1f}" for w, j in zip(watch, idx)))
