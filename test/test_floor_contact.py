"""The floor in the simulator: contact stiffness, damping, friction, the backstop, and the
thrust-scaled ground effect (quadnn_core.airframe.contact, ground.py)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from quadnn_core.airframe import (
    Airframe,
    AirframeParams,
    ContactParams,
    GroundEffectParams,
    WindParams,
    ground_effect_z,
)
from quadnn_core.airframe.contact import ContactConstants, normal_force, resting_depth
from quadnn_core.config import ConfigError, from_mapping
from quadnn_core.types import Command

OFF = Command(0.0, np.zeros(3))


def _params(**kw: object) -> AirframeParams:
    """The paper's vehicle with the floor, no wind, no ground effect (unless given)."""
    base = AirframeParams(wind=WindParams(enabled=False),
                          ground=GroundEffectParams(enabled=False))
    return dataclasses.replace(base, **kw)  # type: ignore[arg-type]


def _fly(af: Airframe, st: object, seconds: float, cmd: Command = OFF) -> list[object]:
    rng = np.random.default_rng(0)
    out = []
    for _ in range(round(seconds / af.dt)):
        st, _ = af.step(st, cmd, af.dt, rng)  # type: ignore[arg-type]
        out.append(st)
    return out


def test_a_vehicle_started_on_the_floor_rests_there_without_drift() -> None:
    # given a vehicle placed on the floor with its rotors off
    p = _params()
    af = Airframe(p)
    st = af.initial_state([0.3, -0.2, 0.0])
    # then it starts at the depth where the floor carries its weight, rotors stopped
    assert st.p[2] == pytest.approx(p.hover_thrust / p.contact.stiffness, rel=1e-12)
    assert not st.rotor_thrust.any()
    # and stays there for 5 s: no sinking, no sliding, no turning
    last = _fly(af, st, 5.0)[-1]
    np.testing.assert_allclose(last.p, st.p, rtol=0, atol=1e-9)  # type: ignore[attr-defined]
    assert np.abs(last.v).max() < 1e-9  # type: ignore[attr-defined]
    assert np.abs(last.Omega).max() < 1e-9  # type: ignore[attr-defined]


def test_a_dropped_vehicle_lands_without_a_bounce_and_settles_on_the_floor() -> None:
    # given a vehicle 5 cm above the floor, rotors off (it lands at ~1 m/s)
    p = _params()
    af = Airframe(p)
    states = _fly(af, af.initial_state([0.0, 0.0, -0.05]), 1.0)
    z = np.array([s.p[2] for s in states])  # type: ignore[attr-defined]
    first = int(np.argmax(z > 0.0))
    # then the critically damped contact stops it a few mm deep and never throws it back up
    assert 0.0 < z.max() < p.contact.max_penetration
    assert z[first:].min() > -1e-4
    assert z[-1] == pytest.approx(resting_depth(p), rel=1e-3)
    assert abs(states[-1].v[2]) < 1e-4  # type: ignore[attr-defined]


def test_friction_stops_a_sliding_vehicle_in_the_coulomb_distance() -> None:
    # given a vehicle sliding at 1 m/s on the floor, rotors off
    p = _params()
    af = Airframe(p)
    v0 = 1.0
    states = _fly(af, af.initial_state([0.0, 0.0, 0.0], v0=[v0, 0.0, 0.0]), 1.0)
    # then it stops after v0^2 / (2 mu g) (Coulomb friction; the regularisation below the
    # slip speed adds a little), and stays stopped
    mu_g = p.contact.friction * p.gravity
    assert states[-1].p[0] == pytest.approx(v0 * v0 / (2.0 * mu_g), rel=0.02)  # type: ignore[attr-defined]
    assert abs(states[-1].v[0]) < 1e-3  # type: ignore[attr-defined]
    assert abs(states[-1].p[1]) < 1e-12  # type: ignore[attr-defined]


def test_a_landed_vehicle_levels_and_stops_spinning() -> None:
    # given a vehicle on the floor tilted by 0.2 rad and yawing at 5 rad/s
    p = _params()
    af = Airframe(p)
    a = 0.2
    R0 = np.array([[1.0, 0.0, 0.0], [0.0, math.cos(a), -math.sin(a)],
                   [0.0, math.sin(a), math.cos(a)]])
    states = _fly(af, af.initial_state([0.0, 0.0, 0.0], R0=R0, Omega0=[0.0, 0.0, 5.0]), 2.0)
    last = states[-1]
    # then the feet level it and their friction stops the spin
    assert last.R[2, 2] > 1.0 - 1e-9  # type: ignore[attr-defined]
    assert np.abs(last.Omega).max() < 1e-3  # type: ignore[attr-defined]


def test_the_normal_force_pushes_in_proportion_and_never_pulls() -> None:
    c = ContactConstants.of(_params())
    k, d = 5000.0, 70.0
    assert normal_force(0.001, 0.0, c) == pytest.approx(k * 0.001)
    assert normal_force(0.001, 0.01, c) == pytest.approx(k * 0.001 + d * 0.01)
    assert normal_force(0.001, -1.0, c) == 0.0  # leaving fast: no suction
    assert normal_force(-0.001, 1.0, c) == 0.0  # above the floor
    assert ContactConstants.of(_params(floor=False)).k == 0.0


def test_the_backstop_holds_a_fast_fall_at_the_largest_penetration() -> None:
    # given a vehicle hitting the floor at 20 m/s with a soft contact
    p = _params(contact=ContactParams(stiffness=500.0, damping=20.0))
    af = Airframe(p)
    states = _fly(af, af.initial_state([0.0, 0.0, -0.02], v0=[0.0, 0.0, 20.0]), 0.5)
    # then it never goes deeper than max_penetration
    assert max(s.p[2] for s in states) <= p.contact.max_penetration  # type: ignore[attr-defined]


def test_a_contact_too_stiff_for_the_integrator_is_refused_naming_it() -> None:
    with pytest.raises(ConfigError, match=r"contact\.stiffness.*too fast for RK4"):
        from_mapping(AirframeParams, {"contact": {"stiffness": 5e6}})
    with pytest.raises(ConfigError, match=r"contact\.damping"):
        from_mapping(AirframeParams, {"contact": {"damping": 1e4}})


@pytest.mark.parametrize("h", [0.02, 0.05, 0.2, 0.49])
def test_thrust_scaled_ground_effect_is_the_bounded_one_times_thrust_over_weight(
        h: float) -> None:
    bounded = GroundEffectParams()
    scaled = GroundEffectParams(form="thrust_scaled")
    for ratio in (0.0, 0.3, 1.0, 1.7):
        assert ground_effect_z(scaled, h, ratio) == pytest.approx(
            ratio * ground_effect_z(bounded, h), rel=1e-14, abs=0.0)
    assert ground_effect_z(scaled, 0.5, 1.0) == 0.0


def test_with_the_rotors_stopped_the_thrust_scaled_ground_effect_gives_no_lift() -> None:
    # given a vehicle 2 cm up: the paper's force lifts 2/3 of its weight with no thrust
    for form, lifts in (("bounded", True), ("thrust_scaled", False)):
        p = _params(ground=GroundEffectParams(form=form))
        af = Airframe(p)
        v_dot, _ = af.accelerations(af.initial_state([0.0, 0.0, -0.02]), OFF)
        # then only the thrust-scaled form lets it fall at g
        assert bool(v_dot[2] < 0.5 * p.gravity) is lifts
        if not lifts:
            assert v_dot[2] == pytest.approx(p.gravity, rel=1e-12)
