"""The paper's recommended parameter set (Marchukov & Montano, Sec. 8.5), each value written once.

O_th = 10 % (Sec. 7.2.2, 8.2.2), the safety distance 1.5 R (Sec. 8.2.3) and the memory mode (ii)
"forget empty areas" (Sec. 8.2.4). The components' frozen configs take their defaults from here,
and the mission configuration (`common.mission.config`) composes those configs; its options and
sweep keys take their defaults from the fields.
"""

O_TH = 0.10  # occupancy threshold O_th: an area is dense when its density exceeds it, fraction
SAFETY_FACTOR = 1.5  # dynamic obstacles inflated by this many robot radii (Sec. 8.2.3)
# what the robot remembers of the dynamic areas out of sight (Sec. 8.2.4: modes (i)-(iv))
MEMORY_MODES = ("keep_all", "forget_empty_areas", "forget_all", "forget_in_sight")
MEMORY_MODE = "forget_empty_areas"  # mode (ii), the recommended one
