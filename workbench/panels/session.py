"""The shared SAPIEN session of the page: one env, the decision-time agent and a worker thread.

:class:`SceneSession` owns the env, the agent and the thread. Everything that touches the
simulator runs in that thread; GUI callbacks only :meth:`~SceneSession.submit` commands, so a slow
step never blocks the page or another tab. Listeners registered with
:meth:`~SceneSession.add_listener` are called in the worker thread after each step, each decision
and each (re)build of the scene.

Stepping: the session drives the evaluation's own :class:`~workbench.runners.agent.ChunkAgent`
through its public steps (``observe`` after every env step, ``decide_if_needed``, ``pop_action``:
what ``act`` does in ``workbench eval``), so the page and eval make the same decisions from the
same seed (tested). *Step* runs to the next decision and stops there, before executing any of it,
so the candidates on screen are those of the state on screen and a selector toggle still changes
what will be executed. Without a policy checkpoint the robot is driven by the privileged oracle
expert (the task plan's scripted experts, the ``oracle-expert`` baseline), so a newcomer sees the
robot act before anything is trained: no candidates then, and *Step* runs one chunk length of it.
"""

from __future__ import annotations

import queue
import threading
import time
import traceback
from dataclasses import replace
from pathlib import Path
from typing import Any, Callable

import numpy as np

from workbench.obs_spec import obs_to_numpy
from workbench.panels.session_state import (  # noqa: F401
    DecisionView,
    EpisodeSettings,
    LoadedModels,
    OracleDriver,
    SceneState,
    critic_for_selector,
    load_models,
    replay_comparison,
)
from workbench.presets import NUM_CANDIDATES
from workbench.vocabulary import PAGE_SELECTORS as SELECTORS

# ------------------------------------------------------------------------------------ session
#: the most candidate chunks a decision of the page samples (the K field's bound, enforced here)
MAX_CANDIDATES = 64


class SceneSession:
    """One env + agent shared by every browser tab, driven by a worker thread."""

    def __init__(
        self,
        run_dir: Path,
        device: str = "cpu",
        num_candidates: int = NUM_CANDIDATES,
        selector: str = "uncertainty",
        depth_resolution: int = 64,
        seed: int = 0,
        settings: EpisodeSettings | None = None,
        max_rate_hz: float = 20.0,
    ):
        self.run_dir = Path(run_dir)
        self.device = device
        self.num_candidates = int(num_candidates)
        self.selector = selector
        self.depth_resolution = depth_resolution
        self.seed = seed
        self.max_rate_hz = max_rate_hz
        self.settings = settings or EpisodeSettings()
        self.state = SceneState(settings=self.settings, message="starting the simulator ...")
        self.models = LoadedModels(message="models not loaded yet")
        self.decision: DecisionView | None = None
        self.env = None
        self._env_key: tuple | None = None
        self.agent = None  # the ChunkAgent (None without a policy)
        self.replaying: dict | None = None  # the episode record opened by open_episode
        self._oracle = None  # the OracleDriver moving the robot while there is no policy
        self._commands: queue.Queue = queue.Queue()
        self._listeners: list[Any] = []
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="scene-session", daemon=True)

    # -- public API (any thread) --------------------------------------------------------------
    def start(self) -> "SceneSession":
        self._thread.start()
        return self

    def stop(self, timeout: float = 10.0) -> None:
        self._stop.set()
        self._commands.put(None)
        self._thread.join(timeout)

    def wait_ready(self, timeout: float = 300.0) -> bool:
        return self._ready.wait(timeout)

    def add_listener(self, listener) -> None:
        """``listener`` may define ``on_scene_built(session)``, ``on_state(session, state)`` and
        ``on_decision(session, view)``; all are called in the worker thread."""
        self._listeners.append(listener)

    def submit(self, name: str, *args) -> None:
        """Queue a command for the worker: reset(settings) | play | pause | step | step_action |
        set_selector(name) | set_num_candidates(k) | reload_models(run_dir)."""
        if name not in self._COMMANDS:
            raise ValueError(f"unknown scene command {name!r}")
        self._commands.put((name, args))

    def call(self, fn: Callable[["SceneSession"], Any], timeout: float = 120.0) -> Any:
        """Run ``fn(session)`` in the worker thread (it owns the env) and return its result."""
        done = threading.Event()
        box: dict[str, Any] = {}

        def job(session):
            try:
                box["value"] = fn(session)
            except Exception as exc:  # noqa: BLE001 - handed back to the caller
                box["error"] = exc
            finally:
                done.set()

        self._commands.put(("_call", (job,)))
        if not done.wait(timeout):
            raise TimeoutError("the scene worker did not answer in time")
        if "error" in box:
            raise box["error"]
        return box.get("value")

    @property
    def agent_ready(self) -> bool:
        return self.models.policy is not None

    # -- worker ---------------------------------------------------------------------------------
    _COMMANDS = (
        "reset",
        "play",
        "pause",
        "step",
        "step_action",
        "set_selector",
        "set_num_candidates",
        "reload_models",
        "open_episode",
        "_call",
    )

    def _loop(self) -> None:
        from workbench.runners.actors import set_torch_threads

        set_torch_threads(self.device)
        try:
            self._reload_models(self.run_dir)
            self._reset(self.settings)
        except Exception as exc:  # noqa: BLE001 - shown on the page, the server keeps running
            self._set_message(f"scene failed to start: {exc}")
            traceback.print_exc()
        self._ready.set()
        next_step = time.perf_counter()
        while not self._stop.is_set():
            try:
                timeout = None if not self.state.playing else max(0.0, next_step - time.perf_counter())
                item = self._commands.get(timeout=timeout)
            except queue.Empty:
                item = ("_tick", ())
            if item is None:
                break
            name, args = item
            try:
                if name == "_tick":
                    if self.state.playing:
                        next_step = time.perf_counter() + 1.0 / self.max_rate_hz
                        self._step_action()
                else:
                    getattr(self, "_cmd_" + name.lstrip("_"))(*args)
            except Exception as exc:  # noqa: BLE001 - a bad step must not kill the session
                self.state.playing = False
                self._set_message(f"{name} failed: {exc.__class__.__name__}: {exc}")
                traceback.print_exc()
        if self.env is not None:
            self.env.close()

    def _emit(self, method: str, *args) -> None:
        for listener in list(self._listeners):
            fn = getattr(listener, method, None)
            if fn is not None:
                try:
                    fn(self, *args)
                except Exception:  # noqa: BLE001 - one panel's bug must not stop the others
                    traceback.print_exc()

    def _set_message(self, msg: str) -> None:
        self.state.message = msg
        self._emit("on_state", self.state)

    # commands
    def _cmd_call(self, job) -> None:
        job(self)

    def _cmd_reset(self, settings: EpisodeSettings) -> None:
        self.state.playing = False
        if self.replaying is not None and self.agent is not None:
            self.agent.set_execute_horizon(None)  # a replay's chunk execution ends with it
        self.replaying = None
        self._reset(settings)

    def _cmd_play(self) -> None:
        if self.env is None:
            return
        if self.state.finished:
            self._set_message("episode finished: reset to run another")
            return
        self.state.playing = True
        self._set_message("playing")

    def _cmd_pause(self) -> None:
        self.state.playing = False
        self._set_message("paused")

    def _cmd_step(self) -> None:
        """Execute the rest of the current chunk, then make (and show) the next decision."""
        self.state.playing = False
        if self.env is None or self.state.finished:
            self._set_message("episode finished: reset to run another" if self.env is not None else "no env")
            return
        self.run_to_next_decision()
        self._set_message(f"stepped to t={self.state.t}")

    def run_to_next_decision(self) -> None:
        """(Worker thread; :meth:`call` it from others.) Execute the rest of the chosen chunk and
        make, and show, the next decision; without a policy, one chunk length of the oracle."""
        if self.env is None or self.state.finished:
            return
        if self.agent_ready and not self._selector_available():
            self._decide()  # says which selectors are available
            return
        if not self.agent_ready:
            for _ in range(self._chunk_length()):
                if self.state.finished:
                    break
                self._step_action()
            return
        while self.agent.actions_left and not self.state.finished:
            self._step_action()
        if not self.state.finished:
            self._decide()

    def _cmd_step_action(self) -> None:
        self.state.playing = False
        if self.env is not None and not self.state.finished:
            self._step_action()

    def _cmd_set_selector(self, selector: str) -> None:
        if selector not in SELECTORS:
            raise ValueError(f"selector must be one of {SELECTORS}, got {selector!r}")
        self.selector = selector
        if self.agent_ready and self._selector_available():
            self.agent.set_selector(selector, critic_for_selector(self.models, selector))
        if self.decision is not None and self.agent_ready:
            self._rescore(selector)
        else:
            self._set_message(f"selector {selector}")

    def _cmd_set_num_candidates(self, k: int) -> None:
        # bounded here, not only by the browser's number field: a websocket client can send anything
        self.num_candidates = int(np.clip(int(k), 1, MAX_CANDIDATES))
        if self.agent is not None:
            self.agent.set_num_candidates(self.num_candidates)
        self._set_message(f"K = {self.num_candidates} from the next decision")

    def _cmd_open_episode(self, record: dict) -> None:
        self.open_episode(record)

    def open_episode(self, record: dict) -> None:
        """(Worker thread.) Rebuild an evaluated episode from its record (``workbench eval``'s
        per-episode JSON): its task, layout, start seed, chained targets and step limit, and the
        agent as eval ran it (K, selector, executed actions per chunk, seed). Stepping then replays
        it decision by decision: the agent is eval's own, so the replay is the episode (the end
        state is compared by :meth:`replay_report`). Raises ValueError for records of actors the
        page does not run (the oracle and baseline actors)."""
        from workbench.runners.actors import AGENT_METHODS

        method = str(record.get("method"))
        if method not in AGENT_METHODS:
            raise ValueError(
                f"episode of method {method!r}: the page replays the agent methods "
                f"({', '.join(AGENT_METHODS)}), not the oracle or baseline actors"
            )
        if self.models.policy is None:
            raise ValueError(f"no policy in {self.run_dir}: open the run the episode was evaluated with")
        actor = record.get("actor") or {}
        self.selector = str(actor.get("selector", AGENT_METHODS[method][0]))
        self.num_candidates = int(actor.get("num_candidates", self.num_candidates))
        if not self._selector_available():
            raise ValueError(
                f"episode of method {method!r} needs the selector {self.selector!r}, whose critic "
                f"is not in {self.run_dir}"
            )
        self.agent.set_selector(self.selector, critic_for_selector(self.models, self.selector))
        self.agent.set_num_candidates(self.num_candidates)
        self.agent.set_execute_horizon(actor.get("execute_horizon"))
        self.state.playing = False
        self.replaying = None
        self._reset(
            EpisodeSettings(
                task=str(record["task"]),
                layout_seed=int(record["layout_seed"]),
                episode_seed=int(record["episode_seed"]),
                num_targets=int(record.get("num_targets", 1)),
                agent_seed=int(record["seed"]),
                max_steps=int(record["max_steps"]),
            )
        )
        self.replaying = dict(record)  # set last: a reader that sees it sees the episode's first decision

    def replay_to_end(self) -> dict:
        """(Worker thread.) Step the episode to its end and return :meth:`replay_report`."""
        while self.env is not None and not self.state.finished:
            self._step_action()
        return self.replay_report()

    def replay_report(self) -> dict:
        """The replayed episode against its record (:func:`~workbench.panels.session_state.replay_comparison`)."""
        if self.replaying is None:
            raise ValueError("no episode opened from a results file")
        from workbench.runners.rollout import episode_end_state

        return replay_comparison(self.state, episode_end_state(self.env), self.replaying)

    def _cmd_reload_models(self, run_dir: Path) -> None:
        self._reload_models(Path(run_dir))
        self._reset(self.settings)

    # internals
    def _reload_models(self, run_dir: Path) -> None:
        self.run_dir = Path(run_dir)
        self.models = load_models(self.run_dir, self.device)
        self.agent = None
        if self.models.policy is None:
            return
        from workbench.runners.agent import ChunkAgent

        # the selector's critic, or any for the display scores; a critic selector without its
        # critic stands the robot still until another is chosen (see _selector_available)
        selector = self.selector if self._selector_available() else "random"
        self.agent = ChunkAgent(
            self.models.policy,
            critic=critic_for_selector(self.models, selector),
            selector=selector,
            num_candidates=self.num_candidates,
            seed=self.seed,
            device=self.device,
        )

    def available_selectors(self) -> list[str]:
        if self.models.policy is None:
            return []
        return [s for s in SELECTORS if s in ("random", "single") or critic_for_selector(self.models, s) is not None]

    def _selector_available(self) -> bool:
        return self.selector in self.available_selectors()

    def _chunk_length(self) -> int:
        if self.models.policy is not None:
            return int(self.models.policy.config.horizon)
        return 8

    def _reset(self, settings: EpisodeSettings) -> None:
        from workbench.scenes.make import make_env

        t0 = time.perf_counter()
        rebuilt = False
        # the depth cameras render at the resolution the policy was trained on
        if self.models.policy is not None:
            res = int(self.models.policy.config.depth_shape[0])
        else:  # no policy: nothing to match, keep the env we have
            res = self._env_key[2] if self._env_key is not None else self.depth_resolution
        key = (settings.task, settings.num_targets, res)
        if self.env is None or key != self._env_key:
            if self.env is not None:
                self.env.close()
                self.env = None
            self._set_message(f"building {settings.task} (layout {settings.layout_seed}) ...")
            self.env = make_env(
                settings.task,
                layout_seed=settings.layout_seed,
                obs_mode="depth",
                num_targets=settings.num_targets,
                depth_resolution=res,
            )
            self._env_key = key
            rebuilt = True
        old_layout = self.env.unwrapped.layout_seed
        obs, _ = self.env.reset(seed=settings.episode_seed, options={"layout_seed": settings.layout_seed})
        rebuilt = rebuilt or old_layout != settings.layout_seed or getattr(self, "_built_for", None) is not self.env
        self._built_for = self.env
        self.settings = replace(settings)
        self.state = SceneState(settings=self.settings)
        self.state.obs = obs_to_numpy(obs)
        self.state.base_pose = self.env.unwrapped.base_pose()
        self.decision = None
        if self.agent is not None:
            self.agent.reset(obs, seed=settings.agent_seed)
        self._reset_oracle(settings)
        if rebuilt:  # new bodies: the mirror is rebuilt; otherwise on_state moves the old ones
            self._emit("on_scene_built")
        self.state.message = (
            f"reset {settings.task} layout {settings.layout_seed} episode {settings.episode_seed} "
            f"in {time.perf_counter() - t0:.1f} s"
        )
        if self.models.message:
            self.state.message += " · " + self.models.message
        self._emit("on_state", self.state)
        if self.agent_ready:
            self._decide()

    def _reset_oracle(self, settings: EpisodeSettings) -> None:
        self._oracle = None
        self.state.driver = ""
        if self.agent_ready:
            return
        try:
            self._oracle = OracleDriver(self.env, settings)
        except Exception as exc:  # noqa: BLE001 - the scene still opens, standing still
            self.state.driver = f"no driver (oracle expert unavailable: {exc.__class__.__name__}: {exc})"
            traceback.print_exc()
            return
        self.state.driver = self._oracle.description

    def _oracle_action(self) -> np.ndarray:
        if self._oracle is None:
            return np.zeros(10, np.float32)
        action = self._oracle.act(self.env)
        self.state.driver = self._oracle.description
        return action

    def _decide(self) -> None:
        """The agent's next decision, when its chunk is used up (else nothing), shown."""
        if not self._selector_available():
            self._set_message(
                f"selector {self.selector!r} unavailable (needs critic-{self.selector}); "
                f"available: {', '.join(self.available_selectors()) or 'none'}"
            )
            return
        t0 = time.perf_counter()
        decision = self.agent.decide_if_needed()
        t1 = time.perf_counter()
        if decision is not None:
            self._publish_decision(decision, (t1 - t0) * 1000.0, t1)

    def _rescore(self, selector: str) -> None:
        if not self._selector_available():
            self._set_message(f"selector {selector!r} unavailable (needs critic-{selector})")
            return
        t0 = time.perf_counter()
        decision = self.agent.rescore(self.decision.raw, selector)
        t1 = time.perf_counter()
        if self.agent.actions_left < self.agent.execute_horizon:
            # actions of the old choice already ran: the new choice applies from the next decision
            self._set_message(f"selector {selector}: shown now, executed from the next decision")
        else:
            self.agent.queue(decision, replaces_last=True)
        self._publish_decision(decision, (t1 - t0) * 1000.0, t1)

    def _publish_decision(self, decision, decide_ms: float, result_time: float) -> None:
        from workbench.runners.kinematics import chunk_ghosts

        u = self.env.unwrapped
        base_pose, arm_qpos = u.base_pose(), u.arm_qpos()
        cands = np.asarray(decision.candidates, np.float32)
        base_paths, ee_paths = chunk_ghosts(base_pose, arm_qpos, cands, u)
        scores = None if decision.scores is None else np.asarray(decision.scores, np.float32)
        view = DecisionView(
            number=self.agent.num_decisions,
            t=self.state.t,
            candidates=cands,
            scores=scores,
            chosen=int(decision.chosen),
            selector=str(decision.selector),
            context={k: np.asarray(v) for k, v in decision.context.items()},
            base_pose=base_pose,
            arm_qpos=arm_qpos,
            base_paths=base_paths,
            ee_paths=ee_paths,
            object_world=u.object_world(),
            target_world=u.target_world(),
            layout=u.layout,
            settings=replace(self.settings),
            decide_ms=decide_ms,
            result_time=result_time,
            raw=decision,
        )
        self.decision = view
        self._emit("on_decision", view)

    def _step_action(self) -> None:
        if self.state.finished:
            self.state.playing = False
            return
        if not self.agent_ready:
            action = self._oracle_action()
        elif not self._selector_available():  # the robot waits (no step) for a usable selector
            self.state.playing = False
            self._decide()
            return
        else:
            self._decide()  # shows the decision pop_action would otherwise make unseen
            action = self.agent.pop_action()
        t0 = time.perf_counter()
        obs, reward, terminated, truncated, info = self.env.step(action[None])
        s = self.state
        s.step_ms = (time.perf_counter() - t0) * 1000.0
        s.t += 1
        s.return_sum += float(np.asarray(reward).reshape(-1)[0])
        s.targets_done = int(np.asarray(info["targets_done"]).reshape(-1)[0])
        # info["success"]: the task's check in a task env, the sub-task's in a sub-task env (as eval reads it)
        s.success = bool(np.asarray(info["success"]).reshape(-1)[0])
        limit = self.settings.max_steps
        s.finished = bool(
            np.asarray(terminated).reshape(-1)[0]
            or np.asarray(truncated).reshape(-1)[0]
            or s.success
            or (limit is not None and s.t >= limit)
        )
        if self.agent_ready:
            self.agent.observe(obs)
        s.obs = obs_to_numpy(obs)
        s.base_pose = self.env.unwrapped.base_pose()
        if s.finished:
            s.playing = False
            s.message = f"episode finished at t={s.t}: {'success' if s.success else 'time limit'}"
        self._emit("on_state", s)
        if s.playing and self.agent_ready and not s.finished and self._selector_available():
            self._decide()
