"""The one exception hierarchy of SwarmScan.

Every error a user can cause or fix derives from :class:`SwarmScanError`; the CLI turns these into one
line on stderr and exit code 2. Anything else is a bug and keeps its traceback.
"""


class SwarmScanError(Exception):
    """Base of all errors a user can act on. The message says what is wrong and what to do."""


class ConfigError(SwarmScanError, ValueError):
    """Bad input: a value out of range, a malformed number, an inconsistent configuration."""


class InfeasiblePlanError(SwarmScanError):
    """The mission cannot be flown as asked (battery, separation, geometry); the message says what would fix it."""


class DependencyMissingError(SwarmScanError, ImportError):
    """An optional dependency (extra) or system package is missing; the message names what to install."""


class RenderError(SwarmScanError):
    """No renderer could be created, or rendering failed."""


class DroneError(SwarmScanError):
    """A drone adapter failed: connection, command refused, link lost."""


class SafetyError(SwarmScanError):
    """The safety monitor refused or aborted an action (separation, geofence, battery reserve)."""


class StoreError(SwarmScanError):
    """The run folder or its frame store is unreadable, locked or inconsistent."""


class ReconstructionError(SwarmScanError):
    """Offline photogrammetry failed; the message names the stage and why."""


class InputDataError(SwarmScanError):
    """Input data (images, run folder contents) is missing, unreadable or insufficient."""
