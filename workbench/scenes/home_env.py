"""The shared ManiSkill env of every workbench task: a procedural home, Fetch, one object, a target.

Observation (flat dict, every value batched with a leading num_envs=1 axis, as ManiSkill does):
every low-dimensional key of :data:`workbench.obs_spec.STATE_SPEC` (object, target, end-effector
and drawer handle in the robot base frame and relative to one another, arm joints, holding flag,
drawer opening, a 2-D range scan from physics raycasts), and in obs modes with depth
``head_depth`` / ``hand_depth``: ``fetch_head`` / ``fetch_hand`` depth (R, R), float metres
clipped to ``max_depth``.

Action (10 numbers in [-1, 1]): ``[v, omega, 7 arm joint deltas, gripper]``; mapped onto
ManiSkill's ``pd_joint_delta_pos`` of Fetch (v x1 m/s, omega x3.14 rad/s, arm x0.1 rad, body held
at zero delta so the torso stays up). The gripper is binary after thresholding: >= 0 opens,
< 0 closes.

Grasping: ``grasp_mode="physical"`` uses the gripper's friction only; ``grasp_mode="magic"``
(Habitat style, the paper's simulator) attaches the object (or the drawer handle) with a rigid
SAPIEN drive when the gripper closes within :data:`MAGIC_GRASP_DIST` of it, and releases it when
the gripper opens. A held object is kinematic in effect: no gravity and no contact with the
fingers, so it puts no load on the arm. It happens inside ``env.step`` so recorded actions replay exactly.

Seeding: with ``exact_resets`` (default) a seeded reset rebuilds the scene, so the same
(layout seed, episode seed) and actions give bit-identical states whatever ran before.

Reward: sparse task reward, 1 on the step the object comes to rest released at the current
target. With ``num_targets > 1`` a new target is issued after each success without reset; the
episode succeeds after the last one (``info["targets_done"]`` counts).
"""

from __future__ import annotations

import numpy as np
import sapien
import sapien.physx as physx
import torch
from gymnasium import spaces
from mani_skill.agents.robots.fetch import FETCH_WHEELS_COLLISION_BIT
from mani_skill.envs.sapien_env import BaseEnv
from mani_skill.utils.building.ground import build_ground
from mani_skill.utils.structs.pose import Pose

from workbench.action_spec import ACTION_DIM, ARM_JOINTS, BASE_JOINTS, CONTROL_HZ, GRIPPER_JOINTS, wrap_angle  # noqa: F401
from workbench.scenes.builder import (
    BuiltHome,
    build_home,
    build_object,
    build_target_marker,
    sample_object_spec,
    yaw_to_quat,
)
from workbench.scenes.layout import HomeLayout, Receptacle, generate_layout
from workbench.scenes.sensors import depth_shader_config
from workbench.system.checks import check_positive

TORSO_JOINT = "torso_lift_joint"
TORSO_UP = 0.386
#: Arm pose for driving around: tucked above the base, the object (if held) above the base.
ARM_TUCKED = np.array([1.32, 1.40, -0.20, 1.72, 0.0, 1.66, 0.0])
#: Arm pose for carrying a held object in front of the robot, clear of furniture.
ARM_CARRY = np.array([0.0, -0.6, 0.0, 1.6, 0.0, 0.6, 0.0])
GRIPPER_OPEN = 0.05
#: the bit ManiSkill's Fetch sets in both fingers' collision group 2 (shapes sharing a group-2 bit
#: do not collide): set on the magically held object, the fingers pass through it
FINGER_COLLISION_BIT = 128
MAGIC_GRASP_DIST = 0.06  # m between the finger centre and the object/handle for a magic grasp
FINGERTIP_OFFSET = 0.031  # fingertips sit this far past the gripper_link origin (measured on the Fetch model)
PLACE_TOLERANCE_XY = 0.10  # m
PLACE_TOLERANCE_Z = 0.03  # m above the resting height
REST_SPEED = 0.05  # m/s: "resting"
#: physics steps that establish the contact of a physical grasp in a start state that holds
PHYSICAL_GRASP_SETTLE_STEPS = 5
#: Reset options that widen the starts holding the object toward the states the chain of learned
#: skills hands over (absent by default, so the committed demos replay unchanged; each is drawn
#: from the episode's own variation generator, so the rest of the start is the same with or
#: without them). ``hold_offset_std``: std (m, each axis of the gripper frame) of the held
#: object's offset from the finger centre, where a learned pick leaves it (the sub-task starts
#: otherwise snap it to the fingers). ``open_drawer_share``: the share of place starts with the
#: drawer left open, as the longest task leaves it. Evidence: docs/findings.md, "The place's
#: hand-over".
HOLD_OFFSET_OPTION = "hold_offset_std"
OPEN_DRAWER_OPTION = "open_drawer_share"
#: the largest held offset a start draws (m; a magic grasp attaches within MAGIC_GRASP_DIST)
HOLD_OFFSET_MAX = 0.045
HOLD_OFFSET_STD_MAX = 0.03  # m: the widest std the option takes


def _hold_rigidly(body, held: bool) -> None:
    """Gravity off and the fingers' contact off on a magically held rigid body (``held``), or both back."""
    body.disable_gravity = held
    for shape in body.collision_shapes:
        groups = list(shape.collision_groups)
        groups[2] = groups[2] | FINGER_COLLISION_BIT if held else groups[2] & ~FINGER_COLLISION_BIT
        shape.set_collision_groups(groups)


def start_option(options: dict, key: str, high: float) -> float:
    """The start-variation reset option ``key`` (0 when absent), checked to lie in [0, high]."""
    value = float(options.get(key, 0.0))
    if not 0.0 <= value <= high:
        raise ValueError(f"reset option {key!r} must be in [0, {high:g}], got {value}")
    return value


class HomeEnv(BaseEnv):
    """Base class of all workbench envs (tasks and sub-task envs). Subclasses define
    :meth:`_sample_episode` (start distribution) and :meth:`_subtask_success`."""

    SUPPORTED_ROBOTS = ["fetch", "fetch_lowpoly"]  # fetch_lowpoly: same robot, decimated visuals (fast_render.py)
    SUPPORTED_REWARD_MODES = ("sparse", "none")
    agent: object

    def __init__(
        self,
        *args,
        robot_uids="fetch",
        layout_seed: int = 0,
        num_targets: int = 1,
        depth_resolution: int = 64,
        max_depth: float = 4.0,
        grasp_mode: str = "magic",
        num_distractors: int | None = None,
        exact_resets: bool = True,
        depth_shader: str = "depth-only",
        **kwargs,
    ):
        check_positive("layout_seed", layout_seed, 0, allow_none=False)
        check_positive("num_targets", num_targets, 1, allow_none=False)
        check_positive("depth_resolution", depth_resolution, 1, allow_none=False)
        if grasp_mode not in ("magic", "physical"):
            raise ValueError(f"grasp_mode must be 'magic' or 'physical', got {grasp_mode!r}")
        self.layout_seed = int(layout_seed)
        self.num_targets = int(num_targets)
        self.depth_resolution = int(depth_resolution)
        self.max_depth = float(max_depth)
        self.grasp_mode = grasp_mode
        self.num_distractors = num_distractors
        self.exact_resets = exact_resets
        self.layout: HomeLayout | None = None
        self._magic_drive = None
        self._magic_body = None  # the held object's rigid body (gravity off while held)
        self._magic_held = None  # "object" | "handle" | None
        self._targets_done = 0
        self._reward_now = 0.0
        self._target_xyz = np.zeros(3)
        self._target_receptacle = 0
        sensor_configs = dict(
            width=self.depth_resolution, height=self.depth_resolution, shader_config=depth_shader_config(depth_shader)
        )
        sensor_configs.update(kwargs.pop("sensor_configs", {}) or {})
        kwargs.setdefault("sim_backend", "physx_cpu")
        kwargs.setdefault("render_backend", "sapien_cpu")
        kwargs.setdefault("control_mode", "pd_joint_delta_pos")
        kwargs.setdefault("reward_mode", "sparse")
        if kwargs["control_mode"] != "pd_joint_delta_pos":
            raise ValueError(f"control_mode must be 'pd_joint_delta_pos', got {kwargs['control_mode']!r}")
        super().__init__(*args, robot_uids=robot_uids, sensor_configs=sensor_configs, **kwargs)
        # the workbench's own 10-number action space; the 13-number Fetch one stays internal
        self.single_action_space = spaces.Box(-1.0, 1.0, (ACTION_DIM,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (self.num_envs, ACTION_DIM), np.float32)

    # ------------------------------------------------------------------ ManiSkill hooks
    @property
    def _default_sim_config(self):
        from mani_skill.utils.structs.types import SceneConfig, SimConfig

        return SimConfig(
            sim_freq=100, control_freq=CONTROL_HZ, scene_config=SceneConfig(enable_enhanced_determinism=True)
        )

    @property
    def _default_human_render_camera_configs(self):
        from mani_skill.sensors.camera import CameraConfig
        from mani_skill.utils import sapien_utils

        pose = sapien_utils.look_at(eye=[-2.0, -2.0, 3.0], target=[1.0, 1.0, 0.0])
        return CameraConfig("render_camera", pose=pose, width=512, height=512, fov=1.2, near=0.01, far=100)

    def _load_agent(self, options: dict):
        super()._load_agent(options, sapien.Pose())

    def _load_scene(self, options: dict):
        self.layout = generate_layout(self.layout_seed)
        self.ground = build_ground(
            self.scene,
            floor_width=int(max(self.layout.extent) * 2 + 4),
            xy_origin=tuple((self.layout.extent / 2).tolist()),
        )
        self.ground.set_collision_group_bit(group=2, bit_idx=FETCH_WHEELS_COLLISION_BIT, bit=1)
        self.home: BuiltHome = build_home(self.scene, self.layout)
        rng = np.random.default_rng(self.layout_seed + 7919)  # object shapes belong to the layout
        self.object_spec = sample_object_spec(rng)
        self.obj, self.obj_mesh = build_object(self.scene, self.object_spec.kind, self.object_spec.size, "object")
        n_d = self.num_distractors if self.num_distractors is not None else int(rng.integers(0, 3))
        self.distractor_specs = [sample_object_spec(rng) for _ in range(n_d)]
        self.distractors = [
            build_object(self.scene, s.kind, s.size, f"distractor_{i}", color=(0.2, 0.35, 0.9))[0]
            for i, s in enumerate(self.distractor_specs)
        ]
        self.target_marker = build_target_marker(self.scene)
        self._hidden_objects.append(self.target_marker)
        joints = {j.name: i for i, j in enumerate(self.agent.robot.get_active_joints())}
        self._arm_idx = torch.tensor([joints[n] for n in ARM_JOINTS])
        self._base_idx = torch.tensor([joints[n] for n in BASE_JOINTS])
        self._gripper_idx = torch.tensor([joints[n] for n in GRIPPER_JOINTS])
        self._torso_idx = joints[TORSO_JOINT]

    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        self._release_magic()
        self._targets_done = 0
        self._reward_now = 0.0
        rng = np.random.default_rng(int(self._episode_seed[0]))
        self._target_rng = np.random.default_rng(int(self._episode_seed[0]) + 1)
        # the start variations' own draws (HOLD_OFFSET_OPTION, OPEN_DRAWER_OPTION): drawing them
        # from ``rng`` would move every later draw of the start (distractors, targets)
        self._variation_rng = np.random.default_rng([int(self._episode_seed[0]), 2])
        # park the distractors on random receptacles first, then let the task place the rest
        self._distractor_slots = []
        self._sample_episode(rng, options)
        self._place_distractors(rng)
        self._update_marker()

    # ------------------------------------------------------------------ episode construction helpers
    def _sample_episode(self, rng: np.random.Generator, options: dict) -> None:
        raise NotImplementedError

    def set_robot(
        self, base_pose: np.ndarray, arm_qpos: np.ndarray = ARM_TUCKED, gripper: float = GRIPPER_OPEN
    ) -> None:
        """Teleport the robot: base (x, y, yaw), arm joints, finger opening; zero velocities."""
        qpos = self.agent.robot.get_qpos().clone()
        qpos[:, self._base_idx] = torch.tensor(base_pose, dtype=qpos.dtype)
        qpos[:, self._arm_idx] = torch.tensor(arm_qpos, dtype=qpos.dtype)
        qpos[:, self._gripper_idx] = gripper
        qpos[:, self._torso_idx] = TORSO_UP
        self.agent.reset(qpos)  # sets qpos, zero qvel, drive targets = qpos
        self.agent.robot.set_qpos(qpos)

    def set_object_pose(self, xyz: np.ndarray, yaw: float = 0.0, actor=None) -> None:
        actor = actor or self.obj
        actor.set_pose(
            Pose.create_from_pq(p=torch.tensor(xyz, dtype=torch.float32)[None], q=torch.tensor(yaw_to_quat(yaw))[None])
        )
        actor.set_linear_velocity(torch.zeros(1, 3))
        actor.set_angular_velocity(torch.zeros(1, 3))

    def set_drawer(self, opening: float) -> None:
        """Drawer joint position in metres (0 = closed)."""
        q = self.home.cabinet.get_qpos().clone()
        q[:] = opening
        self.home.cabinet.set_qpos(q)
        self.home.cabinet.set_qvel(torch.zeros_like(q))

    def drawer_opening(self) -> float:
        return float(self.home.cabinet.get_qpos()[0, 0])

    def object_on_receptacle(self, rng: np.random.Generator, rec_index: int) -> np.ndarray:
        """A resting object centre on receptacle ``rec_index`` within the robot's top-down reach
        band (0.12-0.25 m back from the front edge)."""
        rec = self.layout.receptacles[rec_index]
        along = rng.uniform(-(rec.length / 2 - 0.12), rec.length / 2 - 0.12)
        p = rec.surface_point(along, rng.uniform(0.12, 0.25))
        p[2] += self.object_spec.rest_height + 0.002
        return p

    def object_in_drawer(self, rng: np.random.Generator) -> np.ndarray:
        """A resting object centre in the front part of the (closed) drawer tray, in world frame;
        the front part is what an opened drawer exposes."""
        cab = self.layout.cabinet
        back = rng.uniform(0.08, 0.16)  # from the drawer front, inside the tray
        side = rng.uniform(-0.12, 0.12)
        xy = cab.center_xy + cab.front * (cab.depth / 2 - back) + cab.side * side
        return np.array([xy[0], xy[1], cab.tray_height + self.object_spec.rest_height + 0.002])

    def set_target(self, rec_index: int, rng: np.random.Generator) -> None:
        self._target_receptacle = rec_index
        self._target_xyz = self.object_on_receptacle(rng, rec_index)
        self._target_xyz[2] -= 0.002
        self._update_marker()

    def _update_marker(self) -> None:
        p = self._target_xyz.copy()
        p[2] -= self.object_spec.rest_height - 0.003
        self.target_marker.set_pose(Pose.create_from_pq(p=torch.tensor(p, dtype=torch.float32)[None]))

    def _place_distractors(self, rng: np.random.Generator) -> None:
        for actor, spec in zip(self.distractors, self.distractor_specs):
            rec_i = int(rng.integers(len(self.layout.receptacles)))
            rec = self.layout.receptacles[rec_i]
            # keep 0.15 m from the object and the target, on the back half of the surface
            for _ in range(20):
                p = rec.surface_point(
                    rng.uniform(-(rec.length / 2 - 0.08), rec.length / 2 - 0.08), rng.uniform(0.32, rec.depth - 0.06)
                )
                p[2] += spec.rest_height + 0.002
                far = [np.linalg.norm(p[:2] - q[:2]) > 0.15 for q in (self._target_xyz, self.object_world())]
                if all(far):
                    break
            self.set_object_pose(p, float(rng.uniform(-np.pi, np.pi)), actor)

    def hold_object(self, offset: np.ndarray | None = None) -> None:
        """Put the object in the closed gripper (start states that begin holding): at the finger
        centre, or ``offset`` (m, gripper frame) from it."""
        self.agent.robot.set_qpos(self.agent.robot.get_qpos())
        tcp = self.finger_center()
        if offset is not None:
            tcp = tcp + self.gripper_rotation() @ np.asarray(offset, np.float64)
        self.set_object_pose(tcp, float(self.base_pose()[2]))
        qpos = self.agent.robot.get_qpos().clone()
        width = float(min(self.object_spec.size[0], self.object_spec.size[1]))
        qpos[:, self._gripper_idx] = max(width / 2 - 0.004, 0.0) if self.grasp_mode == "physical" else width / 2
        self.agent.robot.set_qpos(qpos)
        self.agent.controller.controllers["gripper"].reset()
        if self.grasp_mode == "magic":
            self._attach("object")
        else:
            # a physical grasp exists only through contact forces, which PhysX computes in a step:
            # settle a few steps with the drives holding this pose, so the first observation and
            # the experts already see the object held (otherwise they open the hand and drop it)
            for _ in range(PHYSICAL_GRASP_SETTLE_STEPS):
                self.scene.step()

    def start_holding(self, options: dict) -> None:
        """:meth:`hold_object` for a start, with the offset of ``options[HOLD_OFFSET_OPTION]``."""
        std = start_option(options, HOLD_OFFSET_OPTION, HOLD_OFFSET_STD_MAX)
        if std == 0.0:
            return self.hold_object()
        if self.grasp_mode != "magic":  # fingers hold a physical grasp only where they close on it
            raise ValueError(f"reset option {HOLD_OFFSET_OPTION!r} needs grasp_mode='magic', got {self.grasp_mode!r}")
        offset = self._variation_rng.normal(0.0, std, 3)
        norm = float(np.linalg.norm(offset))
        self.hold_object(offset * min(1.0, HOLD_OFFSET_MAX / max(norm, 1e-12)))

    def start_drawer(self, options: dict, opening_range: tuple[float, float]) -> None:
        """Close the drawer, or with the probability ``options[OPEN_DRAWER_OPTION]`` leave it open
        by a uniform draw from ``opening_range`` (m)."""
        share = start_option(options, OPEN_DRAWER_OPTION, 1.0)
        opening = 0.0
        if share > 0.0 and self._variation_rng.random() < share:
            opening = float(self._variation_rng.uniform(*opening_range))
        self.set_drawer(opening)

    def gripper_rotation(self) -> np.ndarray:
        """(3, 3) rotation of the gripper link (the ``tcp`` link) in the world."""
        pose = self.agent.tcp.pose
        return sapien.Pose(pose.p[0].cpu().numpy(), pose.q[0].cpu().numpy()).to_transformation_matrix()[:3, :3]

    # ------------------------------------------------------------------ branching
    def snapshot(self) -> dict:
        """The episode's state, to branch from with :meth:`restore`: the simulator's (ManiSkill's
        state dict: bodies, joints, controller targets) and the task's own (the magic grasp, the
        targets done and the current one, the step count). Branches from one snapshot are not
        bit-identical to the episode that made it: PhysX keeps contact caches outside the state
        (docs/findings.md, "Branching from saved states")."""
        return {
            "sim": self.get_state_dict(),
            "held": self._magic_held,
            "targets_done": self._targets_done,
            "target": (self._target_receptacle, self._target_xyz.copy()),
            "target_rng": self._target_rng.bit_generator.state,
            "elapsed": self._elapsed_steps.clone(),
        }

    def restore(self, snap: dict) -> None:
        """Put the episode back where :meth:`snapshot` took ``snap`` (a held object is attached
        again, with its pose in the hand as it was)."""
        self._release_magic()
        self.set_state_dict(snap["sim"])
        self._targets_done = snap["targets_done"]
        self._target_receptacle, xyz = snap["target"]
        self._target_xyz = xyz.copy()
        self._target_rng.bit_generator.state = snap["target_rng"]
        self._update_marker()
        self._reward_now = 0.0
        self._elapsed_steps[:] = snap["elapsed"]  # else the time limit counts on across branches
        if snap["held"] is not None:
            self._attach(snap["held"])

    # ------------------------------------------------------------------ state accessors (privileged)
    def base_pose(self) -> np.ndarray:
        return self.agent.robot.get_qpos()[0, self._base_idx].cpu().numpy().astype(np.float64)

    def arm_qpos(self) -> np.ndarray:
        return self.agent.robot.get_qpos()[0, self._arm_idx].cpu().numpy().astype(np.float64)

    def object_world(self) -> np.ndarray:
        return self.obj.pose.p[0].cpu().numpy().astype(np.float64)

    def target_world(self) -> np.ndarray:
        return self._target_xyz.copy()

    def object_to_target_xy(self) -> float:
        """Metres (horizontal) between the object and the current target."""
        return float(np.linalg.norm(self.object_world()[:2] - self.target_world()[:2]))

    def finger_center(self) -> np.ndarray:
        a = self.agent
        return ((a.finger1_link.pose.p + a.finger2_link.pose.p) / 2)[0].cpu().numpy().astype(np.float64)

    def handle_world(self) -> np.ndarray:
        # SAPIEN's (C++) pose product: ManiSkill's batched Pose product was a tenth of an
        # oracle-expert step (docs/benchmarks.md, "Timings behind the presets and defaults")
        link = self.home.drawer_link.pose
        pose = sapien.Pose(link.p[0].cpu().numpy(), link.q[0].cpu().numpy())
        return (pose * sapien.Pose(np.asarray(self.home.handle_local, np.float32))).p.astype(np.float64)

    @property
    def targets_done(self) -> int:
        """Placements done this episode (``info["targets_done"]``)."""
        return int(self._targets_done)

    def is_holding(self) -> bool:
        if self.grasp_mode == "magic":
            return self._magic_held == "object"
        return bool(self.agent.is_grasping(self.obj)[0])

    def holding_handle(self) -> bool:
        return self._magic_held == "handle"

    def current_target_receptacle(self) -> Receptacle:
        return self.layout.receptacles[self._target_receptacle]

    # ------------------------------------------------------------------ magic grasp
    def _attach(self, what: str) -> None:
        self._release_magic()
        gripper = self.agent.tcp._objs[0]  # gripper_link component
        if what == "object":
            body = self.obj._objs[0].find_component_by_type(physx.PhysxRigidDynamicComponent)
        else:
            body = self.home.drawer_link._objs[0]
        rel = gripper.entity_pose.inv() * body.entity_pose
        drive = physx.PhysxDriveComponent(body)
        drive.parent = gripper
        drive.pose_in_parent = rel
        drive.pose_in_child = sapien.Pose()
        for setter in (drive.set_limit_x, drive.set_limit_y, drive.set_limit_z):
            setter(0, 0)
        drive.set_limit_twist(0, 0)
        drive.set_limit_cone(0, 0)
        body.entity.add_component(drive)
        if what == "object":
            # rigid in the hand like Habitat's magic grasp: no weight and no squeeze on the arm. Why:
            # the delta controller re-targets the arm at its current joints every step, so any
            # steady load creeps it; the closed fingers pressed the drive-held object unevenly
            # (contact impulses 0.277 / 0.290 a step) and crept the tucked arm 0.014 rad / 100
            # steps (forearm roll) under zero deltas, and a learned driver that did not cancel it
            # sagged the hand 10-50 cm while carrying
            _hold_rigidly(body, True)
            self._magic_body = body
        self._magic_drive = drive
        self._magic_held = what

    def _release_magic(self) -> None:
        if self._magic_drive is not None:
            self._magic_drive.entity.remove_component(self._magic_drive)
        if self._magic_body is not None:
            _hold_rigidly(self._magic_body, False)
            self._magic_body = None
        self._magic_drive = None
        self._magic_held = None

    def _magic_grasp_update(self, gripper_cmd: float) -> None:
        if gripper_cmd >= 0:
            self._release_magic()
            return
        if self._magic_held is not None:
            return
        fc = self.finger_center()
        if np.linalg.norm(fc - self.object_world()) < MAGIC_GRASP_DIST:
            self._attach("object")
        elif np.linalg.norm(fc - self.handle_world()) < MAGIC_GRASP_DIST:
            self._attach("handle")

    # ------------------------------------------------------------------ step
    def _step_action(self, action):
        if action is None:
            return super()._step_action(None)
        a = torch.as_tensor(action, dtype=torch.float32, device=self.device)
        if a.shape[-1] != ACTION_DIM:
            raise ValueError(
                f"action must have {ACTION_DIM} numbers [v, omega, 7 arm deltas, gripper], got shape {tuple(a.shape)}"
            )
        a = a.reshape(-1, ACTION_DIM).clamp(-1, 1)
        grip = torch.where(a[:, 9:10] >= 0, 1.0, -1.0)
        full = torch.cat([a[:, 2:9], grip, torch.zeros(len(a), 3), a[:, 0:2]], dim=1)
        if self.grasp_mode == "magic":
            self._magic_grasp_update(float(grip[0, 0]))
        super()._step_action(full)
        return a

    def _after_control_step(self):
        self._reward_now = 0.0
        if self._targets_done < self.num_targets and self._placed_at_target():
            self._targets_done += 1
            self._reward_now = 1.0
            if self._targets_done < self.num_targets:
                self._issue_next_target()

    def _issue_next_target(self) -> None:
        others = [i for i in range(len(self.layout.receptacles)) if i != self._target_receptacle]
        self.set_target(int(self._target_rng.choice(others)), self._target_rng)

    def _placed_at_target(self) -> bool:
        p = self.object_world()
        d_xy = np.linalg.norm(p[:2] - self._target_xyz[:2])
        d_z = abs(p[2] - self._target_xyz[2])
        slow = float(torch.linalg.norm(self.obj.linear_velocity[0])) < REST_SPEED
        return bool(
            d_xy < PLACE_TOLERANCE_XY
            and d_z < PLACE_TOLERANCE_Z
            and slow
            and not self.is_holding()
            and self._magic_held is None
        )

    def evaluate(self) -> dict:
        holding = self.is_holding()
        task_success = self._targets_done >= self.num_targets
        info = dict(
            task_success=torch.tensor([task_success]),
            targets_done=torch.tensor([self._targets_done]),
            is_grasped=torch.tensor([holding]),
            drawer_opening=torch.tensor([self.drawer_opening()]),
        )
        info["success"] = torch.tensor([bool(self._subtask_success(info))])
        return info

    def _subtask_success(self, info: dict) -> bool:
        """Tasks succeed when all targets are done; sub-task envs override."""
        return bool(info["task_success"][0])

    def compute_sparse_reward(self, obs, action, info):
        return torch.tensor([self._reward_now], dtype=torch.float32)

    # ------------------------------------------------------------------ observations
    def get_obs(self, info: dict | None = None, unflattened: bool = False):
        """Every key of :data:`workbench.obs_spec.STATE_SPEC` (base frame), plus depth in depth modes."""
        if self._obs_mode == "none":
            return dict()
        # one SAPIEN (C++) pose inverse, then plain matrix products: ManiSkill's batched Pose
        # products were most of a physics step (docs/benchmarks.md)
        bl = self.agent.base_link.pose
        world_to_base = sapien.Pose(bl.p[0].cpu().numpy(), bl.q[0].cpu().numpy()).inv().to_transformation_matrix()

        def in_base(xyz) -> torch.Tensor:
            rel = world_to_base[:3, :3] @ np.asarray(xyz, np.float64) + world_to_base[:3, 3]
            return torch.as_tensor(rel, dtype=torch.float32)[None]

        obj, tgt, tcp, handle = (
            in_base(x) for x in (self.object_world(), self._target_xyz, self.finger_center(), self.handle_world())
        )
        qvel = self.agent.robot.get_qvel()
        # the base joints move in the world frame (x, y, yaw): the same rotation puts x, y in the base's
        vx, vy, yaw_rate = (float(v) for v in qvel[0, self._base_idx])
        forward, left = world_to_base[:2, :2] @ np.array([vx, vy])
        obs = dict(
            object_pos=obj,
            target_pos=tgt,
            arm_qpos=self.agent.robot.get_qpos()[:, self._arm_idx].float(),
            arm_qvel=qvel[:, self._arm_idx].float(),
            base_vel=torch.tensor([[forward, left, yaw_rate]], dtype=torch.float32),
            is_grasped=torch.tensor([[float(self.is_holding())]]),
            tcp_pos=tcp,
            object_rel_tcp=obj - tcp,
            target_rel_object=tgt - obj,
            target_rel_tcp=tgt - tcp,
            handle_pos=handle,
            handle_rel_tcp=handle - tcp,
            drawer_opening=torch.tensor([[self.drawer_opening()]], dtype=torch.float32),
            base_scan=torch.as_tensor(self.base_scan(), dtype=torch.float32)[None],
        )
        if self.renders_depth:
            obs.update(self.render_depth())
        return obs

    def base_scan(self) -> np.ndarray:
        """The base's 2-D range scan (:func:`workbench.scenes.sensors.range_scan`): no rendering."""
        from workbench.scenes.sensors import range_scan

        return range_scan(self.scene.px, self.base_pose())

    @property
    def renders_depth(self) -> bool:
        return bool(self.obs_mode_struct.visual.depth)

    def render_depth(self) -> dict[str, torch.Tensor]:
        """Both depth cameras (:func:`workbench.scenes.sensors.render_depth`)."""
        from workbench.scenes.sensors import render_depth

        return render_depth(self)

    # ------------------------------------------------------------------ layout switching
    def reset(self, seed=None, options=None):
        options = dict(options or {})
        if "layout_seed" in options:
            new = int(options.pop("layout_seed"))
            check_positive("layout_seed", new, 0, allow_none=False)
            if new != self.layout_seed:
                self.layout_seed = new
                options["reconfigure"] = True
        if self.exact_resets and seed is not None:
            # PhysX keeps solver/contact caches across plain resets, so episode k after other
            # episodes drifts ~1e-5 m from the same episode in a fresh env; rebuilding the scene
            # (a fraction of a second: docs/benchmarks.md) makes a seeded reset bit-identical, which
            # exact replay relies on.
            options["reconfigure"] = True
        if options.get("reconfigure"):
            self._release_magic()
        return super().reset(seed=seed, options=options)
