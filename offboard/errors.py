"""One exception tree for the whole package; the CLI maps each class to its exit code, once.

Every error a user can cause (a bad option, file, URL or parameter; a vehicle that refuses or
never answers) is an :class:`OffboardError` whose message says what to change. The CLI prints
it on one line and exits with the class's ``exit_code``; no traceback. Anything else is a bug.

::

    OffboardError                      2  (exit code)
    ├── UsageError                     2  bad option, URL, file, directory
    ├── ControlError (ValueError)      2  the numeric core: bad parameter set or design
    │   ├── ParameterError             2
    │   └── DesignError                2
    ├── DivergedError                  3  a run left the angle envelope
    ├── LinkError                      4  the vehicle did not answer / the stream stopped
    │   └── LinkTimeoutError (TimeoutError)
    ├── VehicleRefusedError            5  a command or parameter set was refused
    │   ├── CommandRejectedError
    │   ├── ParamRefusedError
    │   └── ConfigurationError         6  the vehicle's failsafe configuration is unsafe to fly
    └── EngageError                    7  could not take control (mode not entered)
        ├── ArmError                   8  arming refused until the deadline
        ├── TakeoffError               9  take-off did not reach the altitude
        └── HandBackError             10  no hold mode could be confirmed
    IdentificationError            11  the inner loop could not be identified well enough
"""

from __future__ import annotations

__all__ = [
    "ArmError",
    "CommandRejectedError",
    "ConfigurationError",
    "DivergedError",
    "EngageError",
    "HandBackError",
    "IdentificationError",
    "LinkError",
    "LinkTimeoutError",
    "OffboardError",
    "ParamRefusedError",
    "TakeoffError",
    "UsageError",
    "VehicleRefusedError",
]


class OffboardError(Exception):
    """Base of every error this package raises on purpose."""

    exit_code = 2


class UsageError(OffboardError, ValueError):
    """A command-line option, URL, file or directory is unusable."""


class DivergedError(OffboardError):
    exit_code = 3


class LinkError(OffboardError):
    """The link or the vehicle at its other end stopped answering."""

    exit_code = 4


class LinkTimeoutError(LinkError, TimeoutError):
    """The autopilot did not answer in time."""


class VehicleRefusedError(OffboardError):
    exit_code = 5


class CommandRejectedError(VehicleRefusedError):
    """A command was answered with something other than ACCEPTED."""

    def __init__(self, command: int, result: int, text: str | None = None) -> None:
        super().__init__(text or f"command {command} answered {result}")
        self.command = command
        self.result = result


class ParamRefusedError(VehicleRefusedError):
    """The autopilot answered a PARAM_SET with a value other than the one asked for."""


class ConfigurationError(VehicleRefusedError):
    """The vehicle's configuration would make flying offboard unsafe; the message names the parameters."""

    exit_code = 6


class EngageError(OffboardError):
    """The service could not take control of the vehicle."""

    exit_code = 7


class ArmError(EngageError):
    exit_code = 8


class TakeoffError(EngageError):
    exit_code = 9


class HandBackError(EngageError):
    exit_code = 10


class IdentificationError(OffboardError):
    """An identification flight was cut short, or its fit is too poor to fly on."""

    exit_code = 11
