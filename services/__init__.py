"""mada services: the distributed MADA stack (Marchukov & Montano, Sec. 7-8) as Zenoh processes.

Each sub-package is one process; ``services.runtime`` is the session / pub-sub / liveliness glue
they share. Key names are in ``common.keys``, message types in ``common.messages``.
"""
