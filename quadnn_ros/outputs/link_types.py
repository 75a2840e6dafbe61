"""What the ROS-free stack links (MAVLink, Crazyflie) answer an arm/disarm request with."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class LinkReply:
    """The stack's answer to a request: ``ok`` and a one-line reason."""

    ok: bool
    message: str


@dataclass
class LinkRequest:
    """An arm (``arm``) or disarm request waiting until node time ``deadline`` (s) for the
    stack's status; the link sets ``reply`` (confirmed, refused, or timed out)."""

    arm: bool
    deadline: float
    reply: LinkReply | None = None


__all__ = ["LinkReply", "LinkRequest"]
