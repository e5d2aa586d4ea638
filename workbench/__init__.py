"""workbench: implicit-behavior coordination (flow-matching policy + in-sample-planning critic)
on ManiSkill3 / SAPIEN with Fetch, with a viser UI.

Importing the package changes nothing in the process: the environment a verb runs under (thread
counts, the numeric mode) is set by :func:`workbench.system.environment.prepare`, which the
console script calls first."""
