"""Summarise close_targets_ninth_run.txt: at the first executed close of each traced open-drawer
episode, the hand's lateral offset (base frame) from the handle and from the object behind the
drawer front, the object's bearing and the base's yaw off the drawer axis."""
import re
import sys

import numpy as np

path = sys.argv[1] if len(sys.argv) > 1 else "results/skills/eval-tenth/probes/close_targets_ninth_run.txt"
misses = {int(j) for j in (sys.argv[2].split(",") if len(sys.argv) > 2 else "2,3,9,11,24,13,16".split(","))}
for line in open(path):
    if "CLOSE" not in line:
        continue
    j = int(line.split()[0])
    nums = [float(x) for x in re.findall(r"-?\d+\.\d+", line)]
    h, o, t, yaw = np.array(nums[0:3]), np.array(nums[3:6]), np.array(nums[6:9]), nums[9]
    print(j, "miss" if j in misses else "ok  ", "tcp-handle y %+.3f  tcp-object y %+.3f  object bearing %+.3f  yaw off axis %+.3f"
          % (t[1] - h[1], t[1] - o[1], np.arctan2(o[1], o[0]), yaw))
