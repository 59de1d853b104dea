"""The error family of the planner and the plan file."""


class PlanError(ValueError):
    """A plan, a duct file or a planning step is wrong. The message names the file, key, joint, ring or time."""
