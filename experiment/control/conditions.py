"""The four experimental conditions of Section V as data: which tasks run, which feedback is shown.

N     stack without task 5 (no CG maximisation), no feedback
CG-N  full stack, no feedback
CG-V  full stack + the feedback of eq. (5) drawn as an arrow on the participant's screen
CG-H  full stack + the feedback of eq. (5) rendered as a force on the input device
In all, the operator moves the controlled point with the device.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

FeedbackMode = Literal["none", "arrow", "force"]


@dataclass(frozen=True)
class Condition:
    name: str
    cg_task: bool
    feedback: FeedbackMode
    description: str


CONDITIONS: dict[str, Condition] = {
    c.name: c
    for c in (
        Condition("N", False, "none", "no CG maximisation, no feedback"),
        Condition("CG-N", True, "none", "CG maximisation, no feedback"),
        Condition("CG-V", True, "arrow", "CG maximisation, visual feedback (arrow)"),
        Condition("CG-H", True, "force", "CG maximisation, haptic feedback (force)"),
    )
}


def get_condition(name: str) -> Condition:
    """The condition called ``name``; an unknown name lists the known ones."""
    try:
        return CONDITIONS[name]
    except KeyError:
        known = ", ".join(CONDITIONS)
        raise ValueError(f"unknown condition {name!r}; the conditions are {known}") from None
