"""The simulator service: the simulated robot's sensor bridge (truth side) and the lockstep clock."""
