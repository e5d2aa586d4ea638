"""The observation spec: every key the envs return, and the sets of keys the models read.

One table, imported by the env (which produces the keys), the dataset code (which checks
them), the models and baselines (which concatenate them) and the page (which shows them). All
positions are in the robot **base frame** (x forward, y left, z up, origin at the base centre
on the floor); "tcp" is the centre between the two fingers.

The paper's list (object and target relative to the robot, arm joints, holding flag, two depth
cameras) is the floor. The keys after it exist because the skills need them to be learnable
from few demonstrations: without the end-effector-relative vectors a pick policy has to learn
forward kinematics from the joint angles, and its hand hovered short of the object; Habitat's
and MS-HAB's skills see the same relative vectors.
``base_scan`` is a 2-D range scan like Fetch's base laser, cast in the physics scene (no
rendering), so navigation can see walls and furniture without depth images. The goal and
waypoint keys are what a mapped home gives a navigation stack: the stand poses of the two
navigation modes (the object's receptacle, or the drawer; the target's receptacle) and the
point a short way along the shortest free-space path to each, from the house's occupancy map
(a reactive policy cannot find a doorway from local sensing and 100 demos). The pick path is
read while the object is not held, the place path while it is; the other reads "arrived" (see
``RearrangeEnv.path_observation``: a path kept after it stopped mattering told the policy where
the episode began, and the mode with it).
The joint and base velocities (what MS-HAB's policies see beside the positions) are in every
observation but not among the keys the models read by default: they tell which way the arm is
going where two modes pass the same joint positions in opposite directions (the tuck ending
open_drawer and the unfold starting pick_from_drawer run the same waypoints in front of the same
open drawer, and a policy reading positions alone drove on into the drawer and pushed it shut),
but the six-mode policy that read them (``--inputs state+scan+vel``, same preset and budget) was
worse held out, its misses hands that stopped short of the object, although its validation loss
was lower: the copycat pattern of behaviour cloning with velocity inputs, where the action is
read off the current motion and a hand at rest stays at rest.

Evidence for the key sets: docs/findings.md, "Observation keys beyond the paper's list".
"""

from __future__ import annotations

from dataclasses import fields

import numpy as np

#: Beams of the base range scan, evenly spaced over 360 degrees starting straight ahead,
#: counter-clockwise.
SCAN_BEAMS = 32
#: Range of the scan (metres); beams that hit nothing read this.
SCAN_RANGE_M = 3.0
#: Height of the scan plane above the floor and the radius it starts at (just outside the
#: base's 0.288 m footprint, so beams never hit the robot itself).
SCAN_HEIGHT_M = 0.25
SCAN_START_RADIUS_M = 0.30

#: Look-ahead of the path waypoints (the navigation expert's pure-pursuit look-ahead).
NAV_LOOKAHEAD_M = 0.3

#: key -> (dimension, meaning) of every low-dimensional observation key, in spec order.
STATE_SPEC: dict[str, tuple[int, str]] = {
    "object_pos": (3, "object centre"),
    "target_pos": (3, "current place target (resting object centre)"),
    "arm_qpos": (7, "Fetch arm joint positions, shoulder_pan .. wrist_roll"),
    "arm_qvel": (7, "Fetch arm joint velocities (rad/s), shoulder_pan .. wrist_roll"),
    "base_vel": (3, "base velocity in its own frame: forward, left (m/s), yaw rate (rad/s)"),
    "is_grasped": (1, "1 while the object is held"),
    "tcp_pos": (3, "finger centre (the end-effector)"),
    "object_rel_tcp": (3, "object centre - tcp"),
    "target_rel_object": (3, "target - object centre"),
    "target_rel_tcp": (3, "target - tcp"),
    "handle_pos": (3, "drawer handle"),
    "handle_rel_tcp": (3, "drawer handle - tcp"),
    "drawer_opening": (1, "drawer joint position in metres (0 closed)"),
    "base_scan": (SCAN_BEAMS, f"range scan at {SCAN_HEIGHT_M} m, metres clipped at {SCAN_RANGE_M}"),
    "pick_goal": (4, "where to stand to pick the object: x, y, sin and cos of the yaw to turn"),
    "pick_waypoint": (
        3,
        f"point {NAV_LOOKAHEAD_M} m ahead on the free-space path to pick_goal: x, y; path length left",
    ),
    "place_goal": (4, "where to stand to place at the target: x, y, sin and cos of the yaw to turn"),
    "place_waypoint": (
        3,
        f"point {NAV_LOOKAHEAD_M} m ahead on the free-space path to place_goal: x, y; path length left",
    ),
}
STATE_DIMS: dict[str, int] = {k: v[0] for k, v in STATE_SPEC.items()}
#: The dimensions of each key that are positions in metres relative to the robot, where the
#: models need centimetres near zero and only a direction far away (see :func:`log_scaled_mask`).
POSITION_DIMS: dict[str, tuple[int, ...]] = {
    "object_pos": (0, 1, 2),
    "target_pos": (0, 1, 2),
    "object_rel_tcp": (0, 1, 2),
    "target_rel_object": (0, 1, 2),
    "target_rel_tcp": (0, 1, 2),
    "handle_pos": (0, 1, 2),
    "handle_rel_tcp": (0, 1, 2),
    "pick_goal": (0, 1),
    "pick_waypoint": (0, 1, 2),
    "place_goal": (0, 1),
    "place_waypoint": (0, 1, 2),
}
#: The dimensions that are the sine of a yaw still to turn (the goals' ``sin(dyaw)``): a stand
#: pose needs ~0.01 rad near zero (the drawer expert squares up to 0.006 rad) where the
#: navigation modes span the whole circle (see :func:`log_scaled_mask`).
ANGLE_DIMS: dict[str, tuple[int, ...]] = {"pick_goal": (2,), "place_goal": (2,)}
#: The paper's low-dim observation (what the models read before the skills work).
PAPER_STATE_KEYS = ("object_pos", "target_pos", "arm_qpos", "is_grasped")
#: The map-derived navigation keys.
PATH_KEYS = ("pick_goal", "pick_waypoint", "place_goal", "place_waypoint")
#: The velocity keys (in the observation, read only by the ``state+scan+vel`` input set).
VELOCITY_KEYS = ("arm_qvel", "base_vel")
#: What the models read by default: everything in the spec but the velocities.
STATE_KEYS: tuple[str, ...] = tuple(k for k in STATE_SPEC if k not in VELOCITY_KEYS)
#: Depth camera keys (float metres, (R, R)).
DEPTH_KEYS = ("head_depth", "hand_depth")
#: Named input sets the measurements compare (``--inputs`` of train-policy).
INPUT_SETS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    # name -> (state keys, depth keys)
    "state": (tuple(k for k in STATE_KEYS if k != "base_scan"), ()),
    "state+scan-nopath": (tuple(k for k in STATE_KEYS if k not in PATH_KEYS), ()),
    "state+scan": (STATE_KEYS, ()),
    "state+scan+vel": (STATE_KEYS + VELOCITY_KEYS, ()),
    "state+depth": (tuple(k for k in STATE_KEYS if k != "base_scan"), DEPTH_KEYS),
    "state+scan+depth": (STATE_KEYS, DEPTH_KEYS),
    "paper": (PAPER_STATE_KEYS, DEPTH_KEYS),
}


def state_dim(keys) -> int:
    """Width of the concatenated low-dim state of ``keys``."""
    unknown = [k for k in keys if k not in STATE_DIMS]
    if unknown:
        raise ValueError(f"unknown state key(s) {unknown}; the observation spec has {list(STATE_DIMS)}")
    return sum(STATE_DIMS[k] for k in keys)


def log_scaled_mask(keys, angles: bool = False) -> list[bool]:
    """Per dimension of the concatenated state of ``keys``: whether it is a position of
    :data:`POSITION_DIMS` (or, with ``angles``, a yaw sine of :data:`ANGLE_DIMS`). Why: the six behaviour modes share one standardisation, and in the
    navigation modes the object and the handle are metres away, so a plain mean/std gives the
    last centimetres of a grasp a small fraction of the resolution a one-mode model sees. These
    dimensions are log-scaled before the standardisation (``workbench.models.normalization``).
    The yaw sines have the same problem: the yaw off the drawer axis that told the six-mode
    policy's failed open-drawer episodes from its successes was a fraction of one std of the
    goals' yaw sines over all modes (evidence: docs/findings.md, "Positions and yaw sines on a log scale")."""
    state_dim(keys)
    return [
        i in POSITION_DIMS.get(k, ()) or (angles and i in ANGLE_DIMS.get(k, ()))
        for k in keys
        for i in range(STATE_DIMS[k])
    ]


def obs_to_numpy(obs: dict) -> dict:
    """The env's flat obs dict (torch tensors or arrays with batch dim 1) -> float32 numpy arrays
    without it (what the agent's contexts, the page and the collector store)."""

    out = {}
    for k, v in obs.items():
        if hasattr(v, "detach"):
            v = v.detach().cpu().numpy()
        v = np.asarray(v, np.float32)
        out[k] = v[0] if v.ndim >= 1 and v.shape[0] == 1 else v
    return out


#: What a model config saved before the normalisation's log maps reads as: those models were
#: trained on the plain mean / std and min-max.
PRE_LOG_MAP_DEFAULTS = {"position_log_m": 0.0, "log_angles": False, "base_action_log": 0.0}


def saved_config(cls, d: dict, what: str, retrain: str):
    """A model config dataclass ``cls`` from its saved dict: a one-line error for a checkpoint
    from before this observation spec (no ``state_keys``) or with unknown keys; configs from
    before the log maps get :data:`PRE_LOG_MAP_DEFAULTS`."""

    if "state_keys" not in d:
        raise ValueError(
            f"{what} config has no 'state_keys': the checkpoint predates the observation spec "
            f"(workbench.obs_spec); {retrain}"
        )
    d = {**PRE_LOG_MAP_DEFAULTS, **d}
    unknown = sorted(set(d) - {f.name for f in fields(cls)})
    if unknown:
        raise ValueError(f"{what} config: unknown key(s) {unknown}")
    return cls(**d)


__all__ = [
    "ANGLE_DIMS",
    "DEPTH_KEYS",
    "INPUT_SETS",
    "NAV_LOOKAHEAD_M",
    "PAPER_STATE_KEYS",
    "PATH_KEYS",
    "POSITION_DIMS",
    "PRE_LOG_MAP_DEFAULTS",
    "SCAN_BEAMS",
    "SCAN_RANGE_M",
    "STATE_DIMS",
    "STATE_KEYS",
    "STATE_SPEC",
    "VELOCITY_KEYS",
    "log_scaled_mask",
    "obs_to_numpy",
    "saved_config",
    "state_dim",
]
