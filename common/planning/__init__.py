"""Online planning (paper Sec. 7): the high-level planner (Sec. 7.1, `high_level`), the velocity map of
eq. (6) (`velocity_map`) and the FMM paths of the low-level planner (Sec. 7.2.2, `fmm_path`)."""
