"""The contract every law in :mod:`quadnn_core.controllers` keeps (docs/design.md section 9).

Time convention, once: a law is sampled at times ``t_0 < t_1 < ...``. ``step(x_k, r_k, dt_k)`` with
``dt_k = t_k - t_{k-1}`` first integrates the adaptive laws over the interval that just ended, from
the update the law computed at ``t_{k-1}`` (explicit Euler: the update is a derivative held over
the interval), then computes the command at ``t_k`` from the new state and keeps the update of
``t_k`` pending until the next call. ``dt = None`` (the first sample, a refused interval), a
non-positive or a non-finite ``dt`` integrates nothing. :meth:`Controller.discard_pending` drops
the update of the last sample (anti-windup on a clamped command; frozen adaptation), so nothing is
ever integrated and then undone. A simulator that calls the law once per step with the time since
its previous call gets exactly the scheme the node flies.
"""

from __future__ import annotations

from typing import Any, NamedTuple, Protocol

import numpy as np
from numpy.typing import NDArray

from quadnn_core.controllers.nn_config import VehicleModel
from quadnn_core.types import Command, ReferenceSample, VehicleState

FloatArray = NDArray[np.float64]
Vec3 = tuple[float, float, float]


class Diagnostics(NamedTuple):
    """What a law reports after a step (NED / FRD, SI).

    Attributes
    ----------
    d_hat : (3,) the law's estimate of the lumped disturbance, m/s^2 (NED), comparable to the
        simulator's true ``d``.
    z_p : (3,) the position error the law tracks, m (NED).
    weight_norms, weight_bounds : (3,) norms of the adaptive weights and their projection
        bounds (per axis for the NN law; ``[|W_f|, |W_M|, 0]`` for the geometric law).
    psi_norm, psi_bound : the robust term's norm and bound (0 where the law has none).
    projection_active : a projection acted on the last integration.

    A named tuple: a law reports one per step, at up to 1 kHz.
    """

    d_hat: FloatArray
    z_p: FloatArray
    weight_norms: FloatArray
    weight_bounds: Vec3
    psi_norm: float
    psi_bound: float
    projection_active: bool


class Controller(Protocol):
    """A tracking law with explicit adaptive state (the module states the time convention)."""

    name: str

    @property
    def model(self) -> VehicleModel:
        """The vehicle model the law believes (mass, inertia, delta)."""
        ...

    @property
    def board_damping(self) -> Vec3:
        """Body-rate damping the law leaves to the vehicle's flight board, N m s per FRD axis
        (zeros when the law damps itself): what the board (or its stand-in) must apply."""
        ...

    def step(self, state: VehicleState, reference: ReferenceSample,
             dt: float | None) -> Command:
        """Integrate the pending update over ``dt`` (s, since the previous sample; None: not),
        then the thrust (N) and body torque (N m, FRD) at this sample."""
        ...

    def discard_pending(self) -> None:
        """Drop the update computed at the last sample (it will not be integrated)."""
        ...

    def diagnostics(self) -> Diagnostics:
        """What the last :meth:`step` computed."""
        ...

    def reset(self) -> None:
        """Return the adaptive state to its initial value."""
        ...

    def snapshot(self) -> Any:
        """An independent copy of the adaptive state, the pending update included."""
        ...

    def restore(self, snapshot: Any) -> None:
        """Set the adaptive state from :meth:`snapshot`'s output (ValueError if the shapes do
        not fit this law's configuration)."""
        ...


__all__ = ["Controller", "Diagnostics"]
