"""The process side of every verb: atomic writes, the thread policy, worker-process hygiene, the
numeric mode of runs of record, and background jobs. Nothing here knows about robots."""
