"""A mission: operator requests in order, each sent when the previous one is done.

What ``make run`` and ``quadnn sim --mission FILE`` fly, and what the mission runner node
sends through the controller's services. A step is a mapping ``{do: ACTION, ...arguments}``
with the actions of :meth:`quadnn_core.control.loop.ControlLoop.request` plus ``wait``
(``seconds``). A step is done when the phase it leads to is reached: ``arm`` -> armed,
``takeoff`` / ``goto`` / ``track`` -> hover, ``land`` / ``disarm`` -> idle. A refused step
aborts the mission (the vehicle keeps its phase; the reason is kept).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from quadnn_core.config import ConfigError
from quadnn_core.control.phases import Phase, Reply

#: The phase each action's step waits for.
DONE_AT = {"arm": Phase.ARMED, "takeoff": Phase.HOVER, "goto": Phase.HOVER,
           "track": Phase.HOVER, "land": Phase.IDLE, "disarm": Phase.IDLE}
ARGUMENTS = {"arm": (), "takeoff": ("height",), "goto": ("goal", "yaw"),
             "track": ("trajectory", "duration"), "land": (), "disarm": (),
             "wait": ("seconds",)}


@dataclass(frozen=True)
class Step:
    action: str
    args: Mapping[str, Any] = field(default_factory=dict)


def parse_mission(steps: Sequence[Mapping[str, Any]], source: str = "mission") -> list[Step]:
    """Steps from a list of mappings (a mission file's ``steps``), checked.

    Raises
    ------
    ConfigError
        Naming the step, the key and what was expected.
    """
    out = []
    for i, raw in enumerate(steps):
        if not isinstance(raw, Mapping) or "do" not in raw:
            raise ConfigError(source, f"steps[{i}]", f"expected a mapping with 'do', got {raw!r}")
        action = str(raw["do"])
        if action not in ARGUMENTS:
            raise ConfigError(source, f"steps[{i}].do", f"unknown action {action!r} (expected "
                                                        f"one of {', '.join(ARGUMENTS)})")
        args = {k: v for k, v in raw.items() if k != "do"}
        for k in args:
            if k not in ARGUMENTS[action]:
                raise ConfigError(source, f"steps[{i}].{k}",
                                  f"not an argument of {action} (expected: "
                                  f"{', '.join(ARGUMENTS[action]) or 'none'})")
        if action == "wait" and not (isinstance(args.get("seconds"), int | float)
                                     and args["seconds"] >= 0):
            raise ConfigError(source, f"steps[{i}].seconds", "expected a number of s >= 0")
        if action == "track" and "trajectory" not in args:
            raise ConfigError(source, f"steps[{i}].trajectory", "expected a trajectory name")
        out.append(Step(action, args))
    return out


class MissionRunner:
    """Sends the steps through ``send(t, action, **args) -> Reply`` as each is done.

    Call :meth:`poll` at every tick with the time and the current phase; ``done`` and
    ``failed`` tell how it ended, ``log`` what was sent and answered.
    """

    def __init__(self, steps: Sequence[Step], send: Callable[..., Reply]) -> None:
        self.steps = list(steps)
        self.send = send
        self.k = 0
        self.waiting_for: Phase | None = None
        self.wait_until = -math.inf
        self.failed: str | None = None
        self.log: list[tuple[float, str, bool, str]] = []

    @property
    def done(self) -> bool:
        return self.failed is None and self.k >= len(self.steps) and self.waiting_for is None

    def poll(self, t: float, phase: Phase) -> None:
        if self.failed is not None:
            return
        if self.waiting_for is not None:
            if phase is not self.waiting_for:
                if phase is Phase.IDLE and self.waiting_for is not Phase.IDLE:
                    self.failed = f"disarmed while waiting for {self.waiting_for.value}"
                return
            self.waiting_for = None
        if t < self.wait_until or self.k >= len(self.steps):
            return
        step = self.steps[self.k]
        self.k += 1
        if step.action == "wait":
            self.wait_until = t + float(step.args["seconds"])
            self.log.append((t, "wait", True, f"{step.args['seconds']} s"))
            return
        reply = self.send(t, step.action, **step.args)
        self.log.append((t, step.action, reply.ok, reply.message))
        if not reply.ok:
            self.failed = f"{step.action}: {reply.message}"
            return
        self.waiting_for = DONE_AT[step.action]


__all__ = ["DONE_AT", "MissionRunner", "Step", "parse_mission"]
