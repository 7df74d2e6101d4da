"""Typed failures shared by the library.

`UserInputError` and its subclasses are what a user can cause (a bad map, a bad
scenario, a bad option); CLIs turn them into one line on stderr and exit code 2.
"""


class UserInputError(Exception):
    """Input from the user (file, option, message) that cannot be used."""


class MapError(UserInputError):
    """A map file (YAML, PGM/PNG, OccupancyGrid) that cannot be loaded."""


class ScenarioError(UserInputError):
    """A scenario TOML that cannot be loaded."""


class ConfigError(UserInputError):
    """A configuration value out of range or of the wrong type."""


class PlanningError(Exception):
    """A planner could not produce a result (not a user error)."""


class GoalUnreachable(PlanningError):
    """No traversable path reaches the goal."""


class StartOccupied(PlanningError):
    """The robot's own cell is not traversable."""
