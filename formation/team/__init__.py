"""The three kinds of participant of a run, as plain objects that exchange messages.

- :class:`PlantCore` (``plant_core``): the robots' hardware (dynamics, disturbances, torque limits,
  the command watchdog). Knows nothing of graphs or controllers.
- :class:`FollowerCore` (``follower_core``): one follower's on-board computer: its own sensor
  samples and the shared states of the robots it hears from in, wheel torques and its own shared
  state out.
- :class:`LeaderCore` (``leader_core``): drives the leader robot along its reference and shares its
  state and u_n.

Both control cores receive through :class:`Receiver` and return one :class:`ControlStep` per
control instant. Each participant *receives* messages as they arrive (``receive_*``) and acts at its
own instants (``step``). Network faults are injected inside the receiver, where a message is
received: every participant owns a :class:`~formation.faults.FaultInjector` that decides when (and
whether) a received message becomes visible. The in-process simulation wires these objects together
directly; the networked processes feed them the very same messages from Zenoh. Identical inputs in
the same per-link order give bit-identical outputs, which is what makes a lockstep run over the
network equal to the in-process simulation.
"""

from .common import SIZE_BYTES
from .control_step import ControlStep
from .follower_core import FollowerCore
from .leader_core import LeaderCore
from .plant_core import PlantCore
from .receiver import Receiver

__all__ = ["SIZE_BYTES", "ControlStep", "FollowerCore", "LeaderCore", "PlantCore", "Receiver"]
