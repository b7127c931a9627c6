import numpy as np
import pytest

from forceskill.robot.dmp import DiscreteDMP, DMPError, StepState, canonical_phase

DT = 0.001


def _demo() -> tuple[np.ndarray, np.ndarray]:
    t = np.linspace(0.0, 1.0, 1001)
    y = np.column_stack([np.sin(np.pi * t) ** 2 + t, 0.5 * t**2 - 0.3 * np.sin(2 * np.pi * t)])
    return t, y


@pytest.fixture
def dmp() -> DiscreteDMP:
    return DiscreteDMP().fit([_demo()])


def test_canonical_system_solves_2_16():
    t = np.linspace(0.0, 2.0, 2001)
    x = canonical_phase(t, tau=2.0, alpha_s=3.0)
    assert x[0] == 1.0
    assert np.allclose(np.gradient(x, t, edge_order=2) * 2.0, -3.0 * x, rtol=1e-5)


def test_rollout_reproduces_the_demonstration(dmp):
    t, y = _demo()
    rollout = dmp.rollout(DT)
    assert np.allclose(rollout.t, t)
    assert np.sqrt(np.mean((rollout.position - y) ** 2)) < 2e-3


def test_new_goal_adds_the_critically_damped_step_response(dmp):
    # With beta = alpha / 4, (2.14) makes d = y_new - y obey tau^2 d'' = alpha (beta (D - d) -
    # tau d'), whose solution from rest is D (1 - (1 + w t) exp(-w t)), w = sqrt(alpha beta) / tau.
    shift = np.array([0.3, -0.2])
    base = dmp.rollout(DT, duration=1.5)
    moved = dmp.rollout(DT, goal=dmp.goal_ + shift, duration=1.5)
    omega = np.sqrt(dmp.alpha * dmp.beta) / dmp.tau_
    step = 1.0 - (1.0 + omega * base.t) * np.exp(-omega * base.t)
    assert np.allclose(moved.position - base.position, step[:, None] * shift, atol=5e-3 * 0.3)
    # the response is exactly linear in the goal shift
    double = dmp.rollout(DT, goal=dmp.goal_ + 2 * shift, duration=1.5)
    assert np.allclose(double.position - base.position, 2 * (moved.position - base.position))


def test_new_start_decays_to_the_same_goal(dmp):
    moved = dmp.rollout(DT, start=dmp.start_ + np.array([0.5, 0.5]), duration=1.5)
    base = dmp.rollout(DT, duration=1.5)
    difference = np.linalg.norm(moved.position - base.position, axis=1)
    assert difference[0] == pytest.approx(np.sqrt(0.5))
    assert difference[-1] < 1e-3 * difference[0]


def test_tau_rescales_time(dmp):
    base = dmp.rollout(DT)
    slow = dmp.rollout(DT, tau=2.0)
    assert slow.t[-1] == pytest.approx(2.0)
    # y_slow(t) = y(t / 2): compare at the base times
    resampled = np.column_stack(
        [np.interp(2.0 * base.t, slow.t, slow.position[:, i]) for i in range(2)]
    )
    assert np.abs(resampled - base.position).max() < 2e-3
    assert np.allclose(slow.velocity.max(axis=0), base.velocity.max(axis=0) / 2, rtol=0.02)


def test_several_demonstrations_fit_their_mean():
    t, y = _demo()
    dmp = DiscreteDMP().fit([(t, y + 0.05), (t, y - 0.05)])
    rollout = dmp.rollout(DT)
    assert np.allclose(dmp.goal_, y[-1])
    assert np.sqrt(np.mean((rollout.position - y) ** 2)) < 2e-3


def test_coupling_term_is_applied_each_step(dmp):
    seen = []

    def push(state: StepState) -> np.ndarray:
        seen.append(state.t)
        return np.array([1.0, 0.0])

    pushed = dmp.rollout(DT, coupling=push)
    base = dmp.rollout(DT)
    assert len(seen) == len(base.t) - 1
    assert pushed.position[-1, 0] > base.position[-1, 0]
    assert np.allclose(pushed.position[:, 1], base.position[:, 1])


@pytest.mark.parametrize(
    ("t", "y", "message"),
    [
        (np.array([0.0, 1.0]), np.zeros((2, 1)), "at least"),
        (np.array([0.0, 1.0, 0.5]), np.zeros((3, 1)), "increasing"),
        (np.array([0.0, 0.5, 1.0]), np.array([[0.0], [np.nan], [1.0]]), "NaN"),
        (np.array([0.0, 0.5, 1.0]), np.zeros((4, 1)), "shape"),
    ],
)
def test_bad_demonstrations_are_refused(t, y, message):
    with pytest.raises(DMPError, match=message):
        DiscreteDMP().fit([(t, y)])


def test_rollout_before_fit_is_refused():
    with pytest.raises(DMPError, match="not fitted"):
        DiscreteDMP().rollout(DT)
