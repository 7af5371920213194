"""Exceptions with messages meant for the user (the CLI prints them and exits 2)."""


class UserError(Exception):
    """Bad input from the user: an invalid scenario, an unreadable file, a wrong option."""


class ScenarioError(UserError, ValueError):
    """An invalid scenario; the message names the offending field."""


class BagError(UserError):
    """A bag that cannot be read (missing, corrupt, truncated, missing topics)."""


class ReferenceFileError(UserError):
    """A reference signature file that is corrupt, of an unknown version, or incompatible."""
