"""Path followers (paper Sec. 7.2.3): the reactive follower of Alg. 4-5 (`paper`) behind the `Follower`
protocol and the `FOLLOWERS` registry (`base`)."""

from common.follower.base import FOLLOWERS, Follower, make_follower, register_follower

__all__ = ["FOLLOWERS", "Follower", "make_follower", "register_follower"]
