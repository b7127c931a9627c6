"""Maxwell model: the inverse (5.5) and the forward SLDS simulation (5.3, 5.4) agree."""

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from forceskill.analysis.maxwell import (
    MaxwellParameterError,
    MaxwellSystem,
    simulate_force,
    virtual_displacement,
    virtual_velocity,
)
from forceskill.reference_data import SAMPLE_RATE_HZ, load_trials

DT = 1.0 / SAMPLE_RATE_HZ


def test_default_constants_are_the_thesis_values():
    system = MaxwellSystem()
    assert (system.alpha, system.beta, system.gamma, system.delta) == (-2.0, 1.0, -2.0, 1.0)


def test_constants_follow_stiffness_and_damping():
    system = MaxwellSystem(stiffness=3.0, damping=1.5)
    assert system.alpha == pytest.approx(-2.0)
    assert system.gamma == pytest.approx(-6.0)
    assert system.delta == 3.0
    np.testing.assert_array_equal(system.dynamics_matrix(0.7)[1], [0.0, 0.0, 0.7])
    np.testing.assert_array_equal(system.observation_matrix(), [[-6.0, 3.0, 0.0]])


def test_displacement_is_the_discrete_form_of_5_5():
    force = np.array([1.0, 2.0, 4.0])
    # x[n] = f[n]/E + dt/eta * sum_{k<n} f[k] with E=1, eta=0.5, dt=0.1
    expected = force + 0.2 * np.array([0.0, 1.0, 3.0])
    np.testing.assert_allclose(virtual_displacement(force, 0.1), expected)
    np.testing.assert_allclose(virtual_velocity(force, 0.1), np.diff(expected) / 0.1)


@pytest.mark.parametrize("stiffness, damping", [(1.0, 0.5), (2.5, 0.8), (0.3, 4.0)])
def test_simulating_the_inverse_of_every_reference_profile_gives_it_back(stiffness, damping):
    profiles = np.vstack([t.profiles for t in load_trials()])
    velocity = virtual_velocity(profiles, DT, stiffness, damping)
    simulated = simulate_force(velocity, DT, stiffness, damping, initial_force=profiles[:, 0])
    np.testing.assert_allclose(simulated.force, profiles, atol=1e-10)
    np.testing.assert_allclose(
        simulated.displacement, virtual_displacement(profiles, DT, stiffness, damping), atol=1e-10
    )


def test_forward_simulation_is_euler_on_the_state_space_matrices():
    system = MaxwellSystem()
    velocity = np.array([0.5, 1.5, 1.5, 0.2])
    dt = 0.05
    z = np.array([0.0, 0.0, 1.0])
    outputs = [float((system.observation_matrix() @ z)[0])]
    for v in velocity:
        z = z + dt * system.dynamics_matrix(v) @ z
        outputs.append(float((system.observation_matrix() @ z)[0]))
    np.testing.assert_allclose(simulate_force(velocity, dt).force, outputs, atol=1e-12)


def test_constant_velocity_gives_the_step_like_force_of_a_ramp():
    # A ramp displacement drives the force towards eta * v with time constant eta / E (5.2).
    result = simulate_force(np.full(600, 0.8), dt=0.01)
    assert result.force[-1] == pytest.approx(0.5 * 0.8, rel=1e-3)
    assert np.all(np.diff(result.force) >= -1e-12)


@pytest.mark.parametrize("kwargs", [{"dt": 0.0}, {"dt": np.nan}, {"dt": 0.1, "damping": -1.0}])
def test_bad_coefficients_raise_a_clear_error(kwargs):
    with pytest.raises(MaxwellParameterError):
        virtual_velocity(np.ones(5), **kwargs)


@settings(max_examples=40, deadline=None)
@given(
    force=arrays(np.float64, (3, 50), elements=st.floats(-5, 5)),
    stiffness=st.floats(0.1, 10),
    damping=st.floats(0.1, 10),
    dt=st.floats(1e-3, 0.1),
)
def test_round_trip_holds_for_any_profile_and_coefficients(force, stiffness, damping, dt):
    # Explicit Euler amplifies rounding by |1 - E dt / eta| per step: only the stable, non-
    # oscillating region (E dt / eta < 1, which the published 1 * 0.033 / 0.5 is in) can round trip.
    assume(stiffness * dt / damping < 1.0)
    velocity = virtual_velocity(force, dt, stiffness, damping)
    back = simulate_force(velocity, dt, stiffness, damping, initial_force=force[:, 0]).force
    np.testing.assert_allclose(back, force, atol=1e-8 * (1 + np.abs(force).max()) / dt)
