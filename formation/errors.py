"""The failures a run can end with, each with the exit code the command line gives it.

Library code raises these; only the CLI (``formation.tools.cli.main.run_command``) turns them into
exit codes and one-line messages. The project's other error types derive from them, so that one
``except FormationError`` maps every failure: :class:`BadInput` (exit 2) is the base of
``config.ScenarioError``, ``outdir.OutDirError``, ``rundir.RunDirError``,
``tools.docs.tables.DocsTableError`` and the ROS 2 commands' ``OptionError``; :class:`RunFailed`
(exit 1) of ``tools.viewer.ViewerError`` and ``plant.ros2.session.SessionError``.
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


class Diverged(FormationError, ArithmeticError):
    """Something grew without bound: a law's output, a command or a robot's state is non-finite or
    beyond the physical range of the wire. ``robot`` and ``t_s`` (simulated s) say who and when."""

    exit_code = 4

    def __init__(self, message: str, robot: int | None = None, t_s: float | None = None, what: str = ""):
        super().__init__(message)
        self.robot = robot
        self.t_s = t_s
        self.what = what

    def as_dict(self) -> dict[str, object]:
        """The form diagnostics files and metrics.json report it in."""
        return {"robot": self.robot, "t_s": self.t_s, "what": self.what, "message": str(self)}


class PlantDiverged(Diverged):
    """A robot's state became non-finite: the control went unstable, nothing sensible can be published."""
