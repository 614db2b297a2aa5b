"""The one exception hierarchy of armcal.

Every error armcal raises on purpose derives from :class:`ArmcalError`. Where a built-in
exception means the same thing, the armcal class mixes it in (as ophyd does), so callers may
catch either ``LimitViolation`` or ``ValueError``.

::

    ArmcalError                                  exit code
    ├── ConfigError(ValueError)              2   a YAML file (robot, camera, board, cell, map) is wrong
    │   └── SessionFormatError               4   a session directory is unreadable or of unknown version
    ├── InputDataError(ValueError)           2   a CSV or image given to a command is wrong
    ├── IdentificationError                  3   the solver could not produce a model
    ├── KinematicsError                      3   inverse kinematics found no solution
    ├── VisionError                          2   board spec cannot be made unique, detector misuse
    ├── RoutineError                         4   the automated routine cannot go on (board not in view...)
    ├── SessionError                         4   a session folder cannot be recorded into
    │   ├── SessionLockedError                   another armcal run holds the session's lock
    │   └── SessionWriteError                    a write into the session failed (disk full, I/O error)
    └── DriverError                          4   anything at the hardware edge
        ├── DriverTimeoutError(TimeoutError)     a device did not answer in time
        ├── ConnectionLostError(ConnectionError) the link dropped and reconnection failed
        ├── ProtocolError                        malformed reply, checksum, Modbus exception response
        ├── LimitViolation(ValueError)           a target outside joint limits or step size: nothing sent
        ├── ControllerFault                      the controller reports a fault (``code`` attribute)
        ├── EmergencyStop                        e-stop active
        ├── SettingsMismatch                     the device silently runs other settings than asked
        └── ReplayDivergence                     a replayed operation differs from the recording

Each class carries ``exit_code`` (the column above; subclasses of DriverError inherit 4),
which the command line uses: 2 for bad input or configuration, 3 when identification or
inverse kinematics fails, 4 for hardware, session and routine problems.
"""

from __future__ import annotations

from typing import Any


class ArmcalError(Exception):
    """Base class of every error armcal raises on purpose."""

    exit_code = 1


class ConfigError(ArmcalError, ValueError):
    """A configuration file is missing, unreadable or has a wrong field.

    The message names the file and the key (``robot.yaml: joints[2].alpha: expected a number``).
    """

    exit_code = 2


class InputDataError(ArmcalError, ValueError):
    """Input data (CSV rows, images) is malformed; the message names file, row and column."""

    exit_code = 2


class IdentificationError(ArmcalError):
    """Parameter identification failed (diverged, no identifiable parameter, ...)."""

    exit_code = 3


class KinematicsError(ArmcalError):
    """Inverse kinematics did not converge or every solution violates the joint limits."""

    exit_code = 3


class VisionError(ArmcalError):
    """A board specification that cannot be decoded uniquely, or similar vision misuse."""

    exit_code = 2


class RoutineError(ArmcalError):
    """The automated routine cannot go on: board not in view at the start, too few poses..."""

    exit_code = 4


class SessionError(ArmcalError):
    """A session folder cannot be recorded into: it is in use, or a write into it failed.

    Not a DriverError on purpose: the hardware edge handles DriverErrors (a stop after a
    fault logs a failed stop and goes on), while a session that cannot be written must end the
    run at once, as an interruption the session can be resumed from (docs/reliability.md).
    """

    exit_code = 4


class SessionLockedError(SessionError):
    """Another armcal run holds the session's lock (its pid is in the message)."""


class SessionWriteError(SessionError):
    """A write into the session (an event, an image, a result file) failed: disk full, I/O
    error. What was written before stays; the failed write left nothing behind."""


class DriverError(ArmcalError):
    """Anything that goes wrong at the hardware edge."""

    exit_code = 4


class DriverTimeoutError(DriverError, TimeoutError):
    """A device did not answer (or did not reach a state) in time."""


class ConnectionLostError(DriverError, ConnectionError):
    """The link to a device dropped and bounded reconnection did not restore it."""


class ProtocolError(DriverError):
    """A malformed or unexpected reply: bad checksum, Modbus exception response, garbage."""


class LimitViolation(DriverError, ValueError):
    """A commanded target is outside the configured limits. Nothing was sent."""


class ControllerFault(DriverError):
    """The controller reports a fault; ``code`` holds the controller's fault code."""

    def __init__(self, message: str, code: int | None = None):
        super().__init__(message)
        self.code = code


class EmergencyStop(DriverError):
    """The emergency stop is active."""


class SettingsMismatch(DriverError):
    """A device accepted a setting but runs something else (read back differs)."""


class ReplayDivergence(DriverError):
    """A replayed operation differs from what the recorded session did at that step.

    ``seq``: the recorded event's seq (None at the end of the recording); ``expected``: what
    the recording holds there; ``got``: what the replayed run asked for; ``at_end``: the
    recording ended (a run cut off by kill -9 or Ctrl-C replays up to its cut).
    """

    def __init__(self, message: str, *, seq: int | None = None, expected: Any = None, got: Any = None,
                 at_end: bool = False):
        super().__init__(message)
        self.seq = seq
        self.expected = expected
        self.got = got
        self.at_end = at_end


class SessionFormatError(ConfigError):
    """A session directory is unreadable, truncated before its manifest, or of unknown version."""

    exit_code = 4
