"""Path followers (paper Sec. 7.2.3): the reactive follower of Alg. 4-5 (`paper`) and the Dynamic Window
Approach (`dwa`) behind the `Follower` protocol and the `FOLLOWERS` registry (`base`).

Importing the package imports every follower module, so `FOLLOWERS` is complete."""

from common.follower import dwa, paper  # noqa: F401  (each registers its follower)
from common.follower.base import FOLLOWERS, Follower, make_follower, register_follower

__all__ = ["FOLLOWERS", "Follower", "make_follower", "register_follower"]
