"""mada services: the distributed MADA stack (Marchukov & Montano, Sec. 7-8) as Zenoh processes.

Each sub-package is one process; ``services.runtime`` is the session / pub-sub / liveliness glue
they share. Key names are in ``common.keys``, message types in ``common.messages``.
"""

import os as _os

# One BLAS / OpenMP thread per process, set before numpy loads: the stack runs several processes
# on few cores, and the worker threads OpenBLAS starts in each of them (they spin after a call)
# compete with the processes themselves (`mada up`, small, 300 s: 48.8 s -> 43.6 s wall).
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ.setdefault(_var, "1")
