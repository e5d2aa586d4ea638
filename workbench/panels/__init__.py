"""The viser workbench page: one module per panel, assembled by :mod:`workbench.panels.server`.

* :mod:`~workbench.panels.scene`       the shared SAPIEN session (env, agent, worker thread) and the
  Scene panel (home + Fetch as meshes, play / pause / step / reset, episode settings);
* :mod:`~workbench.panels.candidates`  K candidate chunks as ghost trajectories coloured by critic score;
* :mod:`~workbench.panels.depth`       the two depth images the policy saw;
* :mod:`~workbench.panels.returns`     per-step returns of a demonstration over planning iterations;
* :mod:`~workbench.panels.jobs`        background ``workbench <verb>`` subprocesses, persisted under <run>/jobs;
* :mod:`~workbench.panels.export`      PNG / SVG / PDF figures and the standalone scene HTML under <run>/exports.

Threading: the env belongs to one worker thread (:class:`~workbench.panels.scene.SceneSession`); GUI
callbacks only queue commands for it, so no callback blocks the page for a simulation step.
"""
