"""mada common library: the pure algorithms of MADA (Marchukov & Montano).

Nothing in this package imports zenoh or rerun; the services wrap it.
"""

__version__ = "0.1.0"
