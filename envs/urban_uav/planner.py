"""Placeholder, replaced below."""


class ScriptedPlanner:
    pass
