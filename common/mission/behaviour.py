"""Which missions this code flies: one label, changed by every commit that moves the robot on purpose.

A sweep's run id hashes the mission's configuration and seed, not the code: the same id on two
commits is the same mission only if neither changed how the robot moves. The pinned missions of
tests/test_speed_identity.py catch any change that moves the robot; the commit that re-pins them
on purpose (a fix to the method) gives this label a new value in the same step (the test checks
that the pins were made for this label). `mada sweep` writes it into every run record and takes
runs from an earlier sweep (its own ``--out`` on a rerun, or ``--reuse``) only when their label is
this one, so that a table never mixes the missions of two behaviours.

History (newest first): the label, the commit that moved the robot, what it changed.
- ``disc-rim``: 3cafcc3 (2026-12-24, issue 16), a standpoint sees a cell only from its whole
  stopping disc (the cell and the C-space cells of the disc's rim).
- (no label): every record written before labels existed (runs.jsonl without ``behaviour``).
"""

from __future__ import annotations

MISSION_BEHAVIOUR = "disc-rim"
