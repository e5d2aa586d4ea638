"""The viser workbench page: one module per tab, assembled by :mod:`workbench.panels.server`.

* :mod:`~workbench.panels.session`     the shared SAPIEN session (env, the eval's agent, worker thread);
* :mod:`~workbench.panels.mirror`      the SAPIEN scene mirrored into viser meshes;
* :mod:`~workbench.panels.scene`       the Scene tab (play / pause / step / reset, episode settings);
* :mod:`~workbench.panels.candidates`  K candidate chunks as ghost trajectories coloured by critic score;
* :mod:`~workbench.panels.depth`       the two depth images the policy saw;
* :mod:`~workbench.panels.returns`     return targets over planning iterations, the return map in the house;
* :mod:`~workbench.panels.episodes`    evaluated episodes opened in the scene and replayed;
* :mod:`~workbench.panels.jobs`        the Jobs tab over :mod:`workbench.system.jobs` (background ``workbench <verb>``
  processes, persisted under <run>/jobs) and their curves (:mod:`~workbench.panels.curves`);
* :mod:`~workbench.panels.export`      PNG / SVG / PDF figures and the standalone scene HTML under <run>/exports;
* :mod:`~workbench.panels.headless`    the headless Chromium the browser tests and UI benchmarks open the page in.

Threading: the env belongs to one worker thread (:class:`~workbench.panels.session.SceneSession`); GUI
callbacks only queue commands for it, so no callback blocks the page for a simulation step.
"""
