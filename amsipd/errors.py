"""The one exception hierarchy of amsipd.

Every error that a user can cause or a device can raise derives from :class:`AmsipError`; its
message says what was wrong and what to do. The CLI prints these without a traceback.
"""

from __future__ import annotations


class AmsipError(Exception):
    """Base of every amsipd error."""


class ConfigError(AmsipError):
    """One or more problems in configuration files.

    ``problems`` holds one line per problem, ``FILE: dotted.path: what is wrong (allowed: ...)``.
    """

    def __init__(self, problems: list[str]):
        self.problems = list(problems)
        super().__init__("\n".join(self.problems))


class SceneNotFoundError(ConfigError):
    """A scene or robot name that resolves to no file."""

    def __init__(self, what: str, name: str, tried: list[str]):
        super().__init__(
            [f"{name}: no such {what} (tried {', '.join(tried)}; give a path or a name from config/)"]
        )


class UnreachableError(AmsipError):
    """A target the hand cannot reach (eq. 18 sets E = 0 for the optimizer; callers that need a
    configuration raise this)."""


class OptimizerError(AmsipError):
    """The optimizer cannot produce a result (e.g. an empty population)."""
