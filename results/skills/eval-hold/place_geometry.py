"""place eval episodes: where the released object lies against the target in the final base frame
(x ahead, y left), the yaw off the target's heading and the distance to the target.

    .venv/bin/python results/skills/eval-hold/place_geometry.py <results.json>
"""
import json, sys

import numpy as np

from workbench.scenes.make import make_env
d = json.load(open(sys.argv[1]))
eps = d["episodes"]
env = make_env("place", layout_seed=eps[0]["layout_seed"], obs_mode="state_dict")
for e in eps:
    env.reset(seed=e["episode_seed"], options={"layout_seed": e["layout_seed"]})
    u = env.unwrapped
    tgt = np.asarray(u.target_world(), float)
    stand = u.place_stand_pose()
    b = np.array(e["end_state"]["base_pose"]); o = np.array(e["end_state"]["object"])
    c, s = np.cos(b[2]), np.sin(b[2])
    R = np.array([[c, s], [-s, c]])
    off = R @ (o[:2] - tgt[:2])
    face = np.arctan2(tgt[1]-b[1], tgt[0]-b[0]) - b[2]
    face = (face + np.pi) % (2*np.pi) - np.pi
    dist = np.linalg.norm(tgt[:2]-b[:2])
    print(e["episode_index"], int(e["success"]), "obj-tgt base frame [%.3f %.3f] dz %.3f" % (*off, o[2]-tgt[2]),
          "face err %.3f" % face, "tgt dist %.2f" % dist)
