import numpy as np
import pytest

from forceskill.robot import so3
from forceskill.robot.cartesian_dmp import CartesianStepState
from forceskill.robot.nonholonomic import (
    NonholonomicDMP,
    align_blade_with_velocity,
    bfgs_orientation_adjustment,
    constraint_residual,
    discrete_nonholonomic_force,
    nonholonomic_force,
    numerical_example,
    position_rmse,
    project_onto_blade_plane,
    udwadia_kalaba_force,
)


@pytest.fixture(scope="module")
def example():
    t, positions, rotations = numerical_example()
    dmp = NonholonomicDMP(n_basis=100, alpha=25.0, beta=6.25, alpha_s=1.0).fit(
        t, positions, rotations
    )
    rollouts = {
        mode: dmp.rollout(mode, dt=0.001, tau=1.0)
        for mode in ("regular", "constrained", "optimised")
    }
    return t, positions, rotations, rollouts


def _rmse(rollout, t, positions) -> float:
    return position_rmse(rollout.trajectory.t, rollout.trajectory.position, t, positions)


def test_numerical_example_optimised_rollout_meets_acceptance(example):
    t, positions, _, rollouts = example
    optimised = rollouts["optimised"]
    assert _rmse(optimised, t, positions) <= 0.002
    assert np.abs(optimised.residual).max() <= 1e-9
    assert len(optimised.residual) == len(t)


def test_regular_rollout_violates_and_constrained_rollout_leaves_the_path(example):
    t, positions, _, rollouts = example
    assert np.abs(rollouts["regular"].residual).max() > 1.0
    assert _rmse(rollouts["regular"], t, positions) <= 0.002
    assert np.abs(rollouts["constrained"].residual).max() <= 1e-9
    assert _rmse(rollouts["constrained"], t, positions) > 0.1


def test_demonstration_itself_violates_the_constraint(example):
    t, positions, rotations, _ = example
    velocity = np.gradient(positions, t, axis=0)
    assert np.abs(constraint_residual(rotations, velocity)).max() > 1.0


def test_optimised_rollout_turns_the_blade_to_the_heading(example):
    _, _, _, rollouts = example
    trajectory = rollouts["optimised"].trajectory
    lateral = trajectory.rotation[:, :, 1]
    moving = np.linalg.norm(trajectory.velocity, axis=1) > 1e-3
    heading = (
        trajectory.velocity[moving] / np.linalg.norm(trajectory.velocity[moving], axis=1)[:, None]
    )
    assert np.abs(np.einsum("ni,ni->n", lateral[moving], heading)).max() < 1e-9
    # f_con stays at rounding level: the orientation, not the position, absorbs the constraint
    assert np.abs(rollouts["optimised"].constraint_force).max() < 1e-9
    assert np.abs(trajectory.position - rollouts["regular"].trajectory.position).max() < 1e-9


def test_discrete_force_tends_to_the_continuous_uk_force():
    rng = np.random.default_rng(0)
    rotation = so3.exp_map(rng.normal(size=3))
    omega, acceleration = rng.normal(size=3), rng.normal(size=3)
    velocity = project_onto_blade_plane(rotation, rng.normal(size=3))
    continuous = nonholonomic_force(rotation, omega, velocity, acceleration)
    for dt in (1e-3, 1e-4):
        rotation_next = so3.exp_map(omega * dt) @ rotation
        discrete = discrete_nonholonomic_force(rotation_next, velocity, acceleration, dt)
        assert np.abs(discrete - continuous).max() < 20 * dt * np.abs(continuous).max() + 1e-12
        constrained_velocity = velocity + dt * (acceleration + discrete)
        assert abs(rotation_next[:, 1] @ constrained_velocity) < 1e-14


def test_udwadia_kalaba_with_a_mass_matrix_satisfies_the_constraint():
    rng = np.random.default_rng(1)
    root = rng.normal(size=(4, 4))
    mass = root @ root.T + 4 * np.eye(4)
    a, b, force = rng.normal(size=(2, 4)), rng.normal(size=2), rng.normal(size=4)
    constraint_force = udwadia_kalaba_force(a, b, force, mass)
    acceleration = np.linalg.solve(mass, force + constraint_force)
    assert np.allclose(a @ acceleration, b)
    assert np.allclose(
        udwadia_kalaba_force(a, b, force, np.eye(4)), udwadia_kalaba_force(a, b, force)
    )


def test_projection_onto_the_blade_plane_4_21():
    rotation = so3.exp_map(np.array([0.3, -0.4, 1.0]))
    velocity = np.array([1.0, 2.0, 3.0])
    projected = project_onto_blade_plane(rotation, velocity)
    assert abs(rotation[:, 1] @ projected) < 1e-14
    assert np.allclose(projected + (rotation[:, 1] @ velocity) * rotation[:, 1], velocity)


def test_alignment_is_the_smallest_feasible_rotation():
    rng = np.random.default_rng(2)
    for _ in range(50):
        rotation = so3.exp_map(rng.normal(size=3))
        velocity = rng.normal(size=3)
        aligned = align_blade_with_velocity(rotation, velocity)
        u = velocity / np.linalg.norm(velocity)
        assert abs(aligned[:, 1] @ u) < 1e-14
        assert so3.geodesic_distance(aligned, rotation) == pytest.approx(
            np.arcsin(abs(rotation[:, 1] @ u)), abs=1e-12
        )
    assert align_blade_with_velocity(rotation, np.zeros(3)) is rotation


def test_bfgs_baseline_solves_the_same_step_problem():
    rng = np.random.default_rng(3)
    rotation = so3.exp_map(rng.normal(size=3))
    omega = rng.normal(size=3)
    dt = 1e-3
    velocity = project_onto_blade_plane(rotation, np.array([0.5, 0.2, 0.1]))
    acceleration = np.array([30.0, -20.0, 5.0])
    state = CartesianStepState(
        0.0,
        dt,
        np.zeros(3),
        velocity,
        acceleration,
        rotation,
        omega,
        so3.exp_map(omega * dt) @ rotation,
    )
    unconstrained = discrete_nonholonomic_force(state.rotation_next, velocity, acceleration, dt)
    for objective in ("norm", "squared"):
        solved = bfgs_orientation_adjustment(state, objective)
        force = discrete_nonholonomic_force(solved, velocity, acceleration, dt)
        assert np.linalg.norm(force) < 1e-2 * np.linalg.norm(unconstrained)


def test_new_goal_and_tau_keep_the_constraint(example):
    t, positions, rotations, _ = example
    dmp = NonholonomicDMP().fit(t, positions, rotations)
    rollout = dmp.rollout("optimised", goal=np.array([0.2, 1.3, 0.1]), tau=1.5)
    assert np.abs(rollout.residual).max() <= 1e-9
    assert rollout.trajectory.t[-1] == pytest.approx(1.5)


def test_unknown_mode_is_refused(example):
    t, positions, rotations, _ = example
    with pytest.raises(ValueError, match="mode"):
        NonholonomicDMP().fit(t, positions, rotations).rollout("sideways")
