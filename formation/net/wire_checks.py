"""Plausibility checks a receiver applies to a well-formed message: pure functions of the run's context.

:func:`formation.net.wire.decode` checks what a message is (types, shapes, ranges); these check
whether it can be true here and now: the sender owns the key, ``step`` and ``t_s`` agree, the step
is not beyond what the schedule allows, a start lists every role and a t0 close to now. Each raises
:class:`formation.net.wire.WireError` with its :class:`Reason` (so receivers count it as they count
decoding failures) and returns None when the message passes. docs/wire-contract.md, "Plausibility",
states the same rules.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

from .wire import WireError
from .wire_schema import Reason

STAMP_TOLERANCE_S = 1e-9  # rounding slack between step / physics_hz and t_s computed elsewhere
START_SKEW_S = 10.0  # default: how far from now a start's t0_wall_s may lie (clock offset across hosts)


def role_robots(role: str) -> tuple[str, tuple[int, ...] | None]:
    """(kind, robots) of a role: ``plant`` -> ("plant", None: every robot), ``plant/3-4`` -> ("plant",
    (3, 4)), ``agent/2`` -> ("agent", (2,)), ``leader`` -> ("leader", None). Ids are joined by ``-``."""
    kind, _, rest = role.partition("/")
    if not rest:
        return kind, None
    try:
        return kind, tuple(int(x) for x in rest.split("-"))
    except ValueError:
        return kind, ()  # a malformed role owns nothing


def key_owner_ok(key: str, sender: str, leader_id: int | None) -> bool:
    """True when ``sender`` is a role allowed to put on ``key`` (a full key or the part under
    ``formation/<ns>/``). Owners: robot/<id>/sensor the robot side (``plant``, or ``plant/<ids>``
    listing id); robot/<id>/cmd and share the robot's controller (``agent/<id>``, or ``leader`` for
    ``leader_id``, whose keys are the leader's alone: ``agent/<leader_id>`` owns nothing); clock
    ``plant``; ctl/* ``launcher``; diag/<role> that role."""
    parts = key_suffix(key).split("/")
    head = parts[0]
    if head == "robot":
        if len(parts) != 3:
            return False
        try:
            robot = int(parts[1])
        except ValueError:
            return False
        kind, robots = role_robots(sender)
        if parts[2] == "sensor":
            return kind == "plant" and (robots is None or robot in robots)
        if parts[2] in ("cmd", "share"):
            if sender == "leader":
                return robot == leader_id
            return kind == "agent" and robots is not None and robot in robots and robot != leader_id
        return False
    if head == "diag":
        return "/".join(parts[1:]) == sender
    if head == "ctl":
        return sender == "launcher"
    if head == "clock":
        return len(parts) == 1 and sender == "plant"
    return False


def key_suffix(key: str) -> str:
    """The part of a key under ``formation/<ns>/`` (a key without that prefix is returned as is)."""
    if key.startswith("formation/"):
        return key.split("/", 2)[2] if key.count("/") >= 2 else ""
    return key


def check_sender(key: str, sender: str, leader_id: int | None) -> None:
    """WRONG_SENDER unless ``sender`` owns ``key`` (see :func:`key_owner_ok`)."""
    if not key_owner_ok(key, sender, leader_id):
        raise WireError(Reason.WRONG_SENDER, f"{sender!r} may not put on {key}", sender)


def check_robot(key: str, fields: dict[str, Any]) -> None:
    """WRONG_ROBOT when a message's ``robot`` field differs from the id in its key."""
    robot = fields.get("robot")
    if robot is not None and f"robot/{robot}/" not in key:
        raise WireError(Reason.WRONG_ROBOT, f"{key}: message says robot {robot}")


def step_at(t_s: float, physics_hz: int) -> int:
    """``floor(t_s * physics_hz)``, exactly: the largest step with ``step / physics_hz <= t_s``.

    A bridge stamps a sample measured at ``t_s`` (s since t0) with this step. Computed so that an
    instant on the grid gets its own step despite rounding (0.35 * 1000 is 349.99999999999994).
    """
    k = math.floor(t_s * physics_hz)
    if (k + 1) / physics_hz <= t_s:
        k += 1
    elif k / physics_hz > t_s:
        k -= 1
    return k


def check_stamp(msg_type: str, fields: dict[str, Any], physics_hz: int, control_hz: int | None = None) -> None:
    """BAD_STAMP when ``step`` and ``t_s`` disagree for ``msg_type``.

    sensor: ``step == floor(t_s * physics_hz)`` (t_s is the measurement instant, anywhere in the
    step). cmd, clock: ``t_s == step / physics_hz``. share: ``t_s`` is the instant of the sample its
    content comes from, so ``0 <= t_s <= step / physics_hz + half a control period`` (an agent may run
    a tick late by up to half a period, on the newest sample). Tolerance: STAMP_TOLERANCE_S.
    """
    step, t_s = fields["step"], fields["t_s"]
    grid = step / physics_hz
    eps = STAMP_TOLERANCE_S
    if msg_type == "sensor":
        ok = grid - eps <= t_s < (step + 1) / physics_hz + eps
        rule = f"step = floor(t_s * {physics_hz})"
    elif msg_type == "share":
        late = 0.5 / control_hz if control_hz else 0.0
        ok = t_s <= grid + late + eps
        rule = f"t_s <= step / {physics_hz} + {late:g} s"
    else:
        ok = abs(t_s - grid) <= eps
        rule = f"t_s = step / {physics_hz}"
    if not ok:
        raise WireError(Reason.BAD_STAMP, f"{msg_type} step {step} with t_s {t_s!r}: needs {rule}")


def latest_allowed_step(
    clock: str,
    physics_hz: int,
    tolerance_steps: int,
    *,
    lockstep_step: int | None = None,
    t0_wall_s: float | None = None,
    now_wall_s: float | None = None,
) -> int:
    """The newest step a message may carry now.

    wall: the step of the wall clock now (``floor((now - t0) * physics_hz)``) plus ``tolerance_steps``
    (the contract: one control period, for clock offsets between hosts). lockstep: ``lockstep_step``
    (the newest tick this receiver knows) plus ``tolerance_steps`` (0 for the plant, which owns the
    clock; one control period for a controller, which may hear a neighbour's share of the next tick
    before the plant's sample of it).
    """
    if clock == "lockstep":
        if lockstep_step is None:
            raise ValueError("lockstep needs lockstep_step")
        return lockstep_step + tolerance_steps
    if t0_wall_s is None or now_wall_s is None:
        raise ValueError("wall clock needs t0_wall_s and now_wall_s")
    return step_at(max(0.0, now_wall_s - t0_wall_s), physics_hz) + tolerance_steps


def check_not_future(step: int, latest_allowed: int) -> None:
    """FUTURE_STEP when ``step`` lies beyond ``latest_allowed`` (see :func:`latest_allowed_step`)."""
    if step > latest_allowed:
        raise WireError(Reason.FUTURE_STEP, f"step {step} is beyond {latest_allowed}, the newest the schedule allows")


def check_start(
    fields: dict[str, Any],
    roles: Iterable[str],
    now_wall_s: float,
    max_skew_s: float = START_SKEW_S,
) -> None:
    """BAD_START unless a start lists every role of ``roles`` and its ``t0_wall_s`` lies within
    ``max_skew_s`` of ``now_wall_s``. (That it came from the launcher is :func:`check_sender`'s.)"""
    missing = sorted(set(roles) - set(fields["roles"]))
    if missing:
        raise WireError(Reason.BAD_START, f"start does not list {', '.join(missing)}")
    skew = fields["t0_wall_s"] - now_wall_s
    if abs(skew) > max_skew_s:
        raise WireError(Reason.BAD_START, f"start's t0_wall_s is {skew:+.1f} s from now (allowed +-{max_skew_s:g} s)")
