"""How close the low-poly Fetch's depth images are to the stock Fetch's (the reference renderer).

Two envs of the same task and layout, one with ``robot_uids="fetch"`` (ManiSkill's default camera
path with the stock meshes) and one with ``robot_uids="fetch_lowpoly"``, are put in the same
random states (episode resets over several layouts, then random base poses, arm joints and finger
openings, see ``fast_render.random_robot_state``); both depth cameras are rendered in each and
compared pixel by pixel. Prints the fraction of pixels within ``--tol`` metres over all pixels,
per camera, over the pixels where the reference sees the robot (the only ones that can differ),
and the worst single image.

    .venv/bin/python benchmarks/depth_accuracy.py --poses 300 --layouts 0 1 2
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from workbench.system import environment


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", default="pick", help="task or sub-task mode whose start states are used")
    p.add_argument("--layouts", type=int, nargs="+", default=[0, 1, 2], help="layout seeds")
    p.add_argument("--poses", type=int, default=300, help="robot states in all (spread over the layouts)")
    p.add_argument("--resolution", type=int, default=64, help="depth camera width = height")
    p.add_argument("--tol", type=float, default=0.01, help="metres")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--face-fraction", type=float, default=None, help="override DecimationConfig.face_fraction")
    p.add_argument("--aggressiveness", type=float, default=None, help="override DecimationConfig.aggressiveness")
    p.add_argument("--keep-whole", nargs="*", default=None, help="override DecimationConfig.keep_whole (mesh stems)")
    p.add_argument("--json", default=None, help="also write the figures to this JSON file")
    args = p.parse_args()
    if args.poses < 1:
        raise SystemExit("--poses must be >= 1")

    import torch

    torch.set_num_threads(1)
    from workbench.scenes import fast_render
    from workbench.scenes.make import make_env

    fast_render.FetchLowPoly.decimation = fast_render.decimation_config(
        args.face_fraction, args.aggressiveness, args.keep_whole
    )
    print(f"low-poly decimation: {fast_render.FetchLowPoly.decimation}")
    t0 = time.time()
    ref = make_env(
        args.task, layout_seed=args.layouts[0], obs_mode="depth", depth_resolution=args.resolution, robot_uids="fetch"
    )
    fast = make_env(
        args.task,
        layout_seed=args.layouts[0],
        obs_mode="depth",
        depth_resolution=args.resolution,
        robot_uids=fast_render.LOWPOLY_UID,
    )
    print(f"envs built in {time.time() - t0:.1f} s")
    rng = np.random.default_rng(args.seed)
    within = {k: 0 for k in fast_render.DEPTH_KEYS}
    total = {k: 0 for k in fast_render.DEPTH_KEYS}
    robot_within, robot_total, worst, errors = 0, 0, 1.0, []
    per_layout = int(np.ceil(args.poses / len(args.layouts)))
    done = 0
    for layout in args.layouts:
        for i in range(per_layout):
            if done == args.poses:
                break
            if i % 10 == 0:  # a fresh episode start every 10 states
                for env in (ref, fast):
                    env.reset(seed=args.seed * 100003 + done, options={"layout_seed": layout})
            state = fast_render.random_robot_state(ref, rng)
            for env in (ref, fast):
                fast_render.set_robot_state(env, state)
            a = fast_render.depth_images(ref)
            b = fast_render.depth_images(fast)
            masks = fast_render.robot_pixel_masks(ref)
            for k in fast_render.DEPTH_KEYS:
                err = np.abs(a[k] - b[k])
                ok = err <= args.tol
                within[k] += int(ok.sum())
                total[k] += ok.size
                worst = min(worst, float(ok.mean()))
                robot_within += int(ok[masks[k]].sum())
                robot_total += int(masks[k].sum())
                errors.append(err[masks[k]])
            done += 1
    for env in (ref, fast):
        env.close()
    all_err = np.concatenate(errors) if errors else np.zeros(0)
    fig = dict(
        decimation=str(fast_render.FetchLowPoly.decimation),
        poses=done,
        layouts=args.layouts,
        task=args.task,
        resolution=args.resolution,
        tol_m=args.tol,
        frac_within_all=sum(within.values()) / sum(total.values()),
        frac_within_head=within["head_depth"] / total["head_depth"],
        frac_within_hand=within["hand_depth"] / total["hand_depth"],
        robot_pixel_share=robot_total / sum(total.values()),
        frac_within_robot_pixels=robot_within / max(robot_total, 1),
        median_abs_err_robot_pixels_m=float(np.median(all_err)) if all_err.size else 0.0,
        worst_image_frac_within=worst,
    )
    for k, v in fig.items():
        print(f"{k:32s} {v:.4f}" if isinstance(v, float) else f"{k:32s} {v}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(fig, fh, indent=1)


if __name__ == "__main__":
    environment.prepare()  # the verbs' thread defaults and numeric mode, before torch computes
    main()
