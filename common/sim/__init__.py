"""The simulated world (truth side) of the MADA missions, paper Sec. 8.1.

``Simulator`` (``world.py``) runs the robot (``kinematics.py``), the moving people of
Sec. 8.1.2 (``people.py``), the 360 deg laser (``laser.py``) and the collision
checks (``collision.py``); ``SimConfig`` (``config.py``) holds its parameters.
The planner never imports this package.
"""

from common.sim.config import SimConfig
from common.sim.world import Simulator

__all__ = ["SimConfig", "Simulator"]
