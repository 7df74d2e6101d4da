"""mada services: the distributed MADA stack (Marchukov & Montano, Sec. 7-8) as Zenoh processes.

Three things live here:

- the processes, one folder each: ``simulator``, ``bridge`` (a real robot instead of the
  simulator), ``perception``, ``planner``, ``follower`` (``python -m services.<name>``, ``mada-<name>``);
- ``commands``: the ``mada`` command line (``mada mission``, ``up``, ``offline``, ``sweep``, ``bench``);
- ``runtime``: what every process shares (the Zenoh session and node, the service skeleton,
  lockstep, checkpoints, the mission options, the output files, the healthcheck).

``viz`` is the Rerun / figure adapter. Key names are in ``common.keys``, message types in
``common.messages``.
"""

import os as _os

# One BLAS / OpenMP thread per process, set before numpy loads: the stack runs several processes
# on few cores, and the worker threads OpenBLAS starts in each of them (they spin after a call)
# compete with the processes themselves (`mada up`, small, 300 s: 48.8 s -> 43.6 s wall).
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ.setdefault(_var, "1")
