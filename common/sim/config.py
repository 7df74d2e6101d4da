"""Configuration of the simulated world (the truth side), paper Sec. 8.1.2: `SimConfig`, defined in
`common.world_config` (part of the mission configuration every process reads) and re-exported here.
"""

from common.world_config import SimConfig

__all__ = ["SimConfig"]
