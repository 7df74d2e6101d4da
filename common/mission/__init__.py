"""One monitoring mission: configuration, the three planning-side stages and the in-process runner.

The stages (`PerceptionStage`, `PlannerStage`, `FollowerStage`) are what the Zenoh services
wrap; the in-process runner calls the same objects in the same order, so a distributed lockstep
run and an in-process run of one seed agree exactly.
"""
