"""Time-domain passivity observer/controller: the stiff-wall scenario of the issue and the formulas."""

from __future__ import annotations

import numpy as np
import pytest

from twinscope.app.bench.fixtures import (
    WallContact,
    contact_phases,
    hard_wall,
    soft_fixture,
    wall_contact,
    wall_controller,
)
from twinscope.fixtures import PassivityController, WorkspaceLimitParams

SPEEDS = (0.05, 0.1, 0.2)  # the 0.1 m/s and a slower and a faster hit [m/s]


@pytest.mark.parametrize("speed", SPEEDS)
def test_stiff_wall_rebounds_faster_than_it_came_without_the_controller(speed: float) -> None:
    wall = hard_wall(20_000.0)
    ratios = [wall_contact(c, wall, None)[0] for c in contact_phases(WallContact(speed=speed), count=20)]
    assert min(ratios) > 1.05


@pytest.mark.parametrize("speed", SPEEDS)
def test_stiff_wall_rebounds_at_most_as_fast_with_the_controller(speed: float) -> None:
    wall = hard_wall(20_000.0)
    for contact in contact_phases(WallContact(speed=speed), count=20):
        ratio, acted = wall_contact(contact, wall, wall_controller(contact, "held"))
        assert ratio <= 1.0
        assert acted > 0


def test_regression_naive_pairing_misses_the_active_wall() -> None:
    """f(n) . v(n) credits the zero-order-hold spring with the energy it generates: the wall stays active."""
    wall = hard_wall(20_000.0)
    for contact in contact_phases(WallContact(), count=20):
        ratio, _ = wall_contact(contact, wall, wall_controller(contact, "naive"))
        assert ratio > 1.05


def test_controller_never_acts_on_a_passive_soft_fixture() -> None:
    soft = soft_fixture(WorkspaceLimitParams(normal=(-1.0, 0.0, 0.0), offset=0.0, stiffness=500.0, damping=2.0))
    for speed in SPEEDS:
        for contact in contact_phases(WallContact(speed=speed), count=20):
            ratio, acted = wall_contact(contact, soft, wall_controller(contact, "held"))
            assert acted == 0
            assert 0.0 < ratio < 1.0  # it was touched, and it damped the rebound by itself


def test_observer_pairs_the_held_force_with_the_velocity_over_the_same_interval() -> None:
    T = 0.001
    pc = PassivityController(dt=T, alpha_max=(10.0,), resolution=(0.0,))
    forces = [1.0, -2.0, 0.5]
    velocities = [0.3, -0.1, 0.2, 0.4]
    energy = 0.0
    held = 0.0
    for f, v in zip([*forces, 0.0], velocities, strict=True):
        energy -= T * held * v  # E(n) = E(n-1) - T f_out(n-1) v(n)
        out = pc.command([f], [v])
        assert pc.energy == pytest.approx(energy, abs=1e-15)
        if pc.beta == 0.0:
            assert out == [f]
        held = out[0]
        pc.hold(out)


def test_controller_damper_restores_the_predicted_energy_or_saturates_at_alpha_max() -> None:
    T = 0.001
    pc = PassivityController(dt=T, alpha_max=(20.0,), resolution=(0.0,))
    v = 0.1
    out = pc.command([0.5], [v])  # E = 0, E_p = -T 0.5 0.1 < 0: the force pushes along the motion
    alpha = min(T * 0.5 * v / (T * v * v), 20.0)
    assert out[0] == pytest.approx(0.5 - alpha * v)
    assert pc.beta == pytest.approx(alpha / 20.0)
    pc.reset()
    out = pc.command([50.0], [v])  # would need alpha = 500 N s/m: capped at alpha_max
    assert out[0] == pytest.approx(50.0 - 20.0 * v) and pc.beta == 1.0


def test_dissipating_force_stores_energy_and_needs_no_damper() -> None:
    pc = PassivityController(dt=0.001, alpha_max=(20.0,) * 3, resolution=(1e-5,) * 3)
    for _ in range(100):
        v = [0.1, -0.05, 0.02]
        out = pc.command([-2.0 * x for x in v], v)  # a damper of 2 N s/m
        assert pc.beta == 0.0
        pc.hold(out)
    assert pc.energy > 0.0


@pytest.mark.parametrize("pairing", ["held", "naive"])
@pytest.mark.parametrize("dof", [1, 6])
def test_energy_and_damper_follow_the_formulas_on_every_tick(pairing: str, dof: int) -> None:
    """The observer, the quantisation bound and the shared-beta damper against the module docstring, written out."""
    rng = np.random.default_rng(dof)
    T = 0.001
    alpha_max = rng.uniform(0.05, 20.0, dof)
    resolution = rng.uniform(0.0, 1e-4, dof)
    pc = PassivityController(dt=T, alpha_max=tuple(alpha_max), resolution=tuple(resolution), pairing=pairing)  # type: ignore[arg-type]
    energy, held, before, acted = 0.0, np.zeros(dof), np.zeros(dof), 0
    for n in range(400):
        f_c = np.zeros(dof) if n % 9 == 0 else rng.normal(0.0, 2.0, dof)  # force-free ticks too
        v = rng.normal(0.0, 0.05, dof)
        if pairing == "held":  # E(n) = E(n-1) - T f_out(n-1) . v(n) - the bound of what quantisation hid
            energy -= T * held @ v + 0.5 * resolution @ np.abs(held - before)
        predicted = energy - T * f_c @ v - 0.5 * resolution @ np.abs(f_c - held)
        beta = min(-predicted / (T * alpha_max @ (v * v)), 1.0) if predicted < 0.0 else 0.0
        out = pc.command(list(f_c), list(v))
        np.testing.assert_allclose(out, f_c - beta * alpha_max * v, rtol=1e-12, atol=1e-15)
        assert pc.beta == pytest.approx(beta, rel=1e-12, abs=1e-15)
        acted += beta > 0.0
        rendered = 0.9 * np.array(out)  # what a saturation would leave
        if pairing == "naive":
            energy -= T * rendered @ v + 0.5 * resolution @ np.abs(rendered - held)
        pc.hold(list(rendered))
        assert pc.energy == pytest.approx(energy, rel=1e-12, abs=1e-15)
        before, held = held, rendered
    assert acted > 0
