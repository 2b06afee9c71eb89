"""The failures a run can end with, each with the exit code the command line gives it.

Library code raises these; only the CLI (``formation.tools.cli``) turns them into exit codes and
one-line messages. Scenario files that do not validate raise :class:`formation.config.ScenarioError`
(exit 2, like :class:`BadInput`).
"""

from __future__ import annotations

EXIT_OK = 0
EXIT_INTERRUPTED = 130  # SIGINT, as a shell reports it


class FormationError(Exception):
    """Base of the run's failures; ``exit_code`` is what ``formation`` exits with."""

    exit_code = 1


class RunFailed(FormationError):
    """A run ended badly (a process died, a part was not ready, results are incomplete)."""

    exit_code = 1


class BadInput(FormationError, ValueError):
    """An option or value given by the user is invalid; the message names it."""

    exit_code = 2


class LockstepTimeout(FormationError, TimeoutError):
    """A wait ran out (a lockstep input, the start barrier): the message names what was missing."""

    exit_code = 3


class PlantDiverged(FormationError, ArithmeticError):
    """A robot's state became non-finite: the control went unstable, nothing sensible can be published."""

    exit_code = 4
