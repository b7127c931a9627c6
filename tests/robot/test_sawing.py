"""Tests of the sawing-parameter trajectory generator (thesis 6.1-6.4)."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.exceptions import NotFittedError

from forceskill.robot.sawing import (
    CouplingCoefficients,
    Demonstration,
    PoseTrajectory,
    RhoError,
    SawingModel,
    TrajectoryError,
    apply_behaviour,
    basis_matrix,
    behaviour_power,
    elliptical_arc,
    fit_ar2,
    load_demonstrations_csv,
    make_demonstrations,
    split_nominal,
)


@pytest.fixture(scope="module")
def model() -> SawingModel:
    return SawingModel().fit(make_demonstrations(random_state=0))


def test_larger_rho_gives_lower_behaviour_power_over_seeds(model: SawingModel) -> None:
    nominal = elliptical_arc()
    rhos = [1.0, 3.0, 5.5, 8.0, 10.0]
    power = np.array(
        [
            [behaviour_power(model.generate(rho, nominal, seed)) for seed in range(20)]
            for rho in rhos
        ]
    )
    means = power.mean(axis=1)
    assert np.all(np.diff(means) < 0), means
    assert means[0] > 3 * means[-1]
    # per seed (common random numbers), pronounced sawing beats smooth in every seed
    assert np.all(power[0] > power[-1])


def test_generation_is_seeded(model: SawingModel) -> None:
    nominal = elliptical_arc("lower")
    first = model.generate(4.2, nominal, 7).as_array()
    assert np.array_equal(first, model.generate(4.2, nominal, 7).as_array())
    assert not np.array_equal(first, model.generate(4.2, nominal, 8).as_array())


def test_generated_pose_follows_coupling_of_eq_6_2(model: SawingModel) -> None:
    nominal = elliptical_arc()
    generated = model.generate(2.0, nominal, 1)
    behaviour = generated.z - nominal.z
    apex = int(np.argmax(nominal.y))
    np.testing.assert_allclose(generated.x - nominal.x, 0.2 * behaviour, atol=1e-12)
    np.testing.assert_allclose(generated.pitch - nominal.pitch, -1.2 * behaviour, atol=1e-12)
    np.testing.assert_allclose(
        generated.y[: apex + 1] - nominal.y[: apex + 1], 0.13 * behaviour[: apex + 1], atol=1e-12
    )
    np.testing.assert_allclose(
        generated.y[apex + 1 :] - nominal.y[apex + 1 :], -0.13 * behaviour[apex + 1 :], atol=1e-12
    )


def test_coupling_coefficients_are_configurable() -> None:
    nominal = elliptical_arc()
    behaviour = np.sin(nominal.t * 9.0)
    pose = apply_behaviour(nominal, behaviour, CouplingCoefficients(c_x=1.0, c_y=0.0, c_beta=2.0))
    np.testing.assert_allclose(pose.x - nominal.x, behaviour)
    np.testing.assert_allclose(pose.y, nominal.y)
    np.testing.assert_allclose(pose.pitch - nominal.pitch, 2.0 * behaviour)


def test_split_nominal_is_zero_phase_lowpass() -> None:
    t = np.arange(0, 10, 1 / 30)
    slow, fast = 0.05 * np.sin(2 * np.pi * 0.05 * t), np.sin(2 * np.pi * 5.0 * t)
    nominal, behaviour = split_nominal(slow + fast, 30.0)
    np.testing.assert_allclose(nominal + behaviour, slow + fast)
    core = slice(60, -60)
    assert np.std(behaviour[core] - fast[core]) < 0.15 * np.std(fast)
    with pytest.raises(TrajectoryError, match="Nyquist"):
        split_nominal(t, 30.0, cutoff_hz=20.0)


def test_basis_weights_reconstruct_behaviour_and_ar2_recovers_coefficients() -> None:
    t = np.linspace(0, 5, 151)
    phi = basis_matrix(t, 40)
    np.testing.assert_allclose(phi.sum(axis=1), 1.0)
    rng = np.random.default_rng(0)
    theta = np.zeros(4000)
    for i in range(2, len(theta)):
        theta[i] = 0.3 + 0.5 * theta[i - 1] - 0.4 * theta[i - 2] + 0.1 * rng.standard_normal()
    a1, a2, c, sigma = fit_ar2(theta)
    assert (a1, a2, c, sigma) == pytest.approx((0.5, -0.4, 0.3, 0.1), abs=0.05)


def test_model_learns_sawing_as_oscillatory_ar_dynamics(model: SawingModel) -> None:
    sawing, smooth = model.behaviour_parameters(1.0), model.behaviour_parameters(10.0)
    assert sawing.sigma > 2 * smooth.sigma
    assert sawing.a2 < smooth.a2  # more negative a2: sharper oscillation of the weights
    assert len(model.codes_) == 10


@pytest.mark.parametrize("rho", [0.99, 10.01, float("nan"), float("inf"), -3])
def test_rho_outside_range_is_rejected(model: SawingModel, rho: float) -> None:
    with pytest.raises(RhoError, match=r"\[1, 10\]"):
        model.generate(rho, elliptical_arc(), 0)


def test_malformed_trajectories_are_rejected(model: SawingModel) -> None:
    t = np.linspace(0, 5, 151)
    good = dict(t=t, x=t, y=t, z=t, pitch=t)
    with pytest.raises(TrajectoryError, match="differ in length"):
        PoseTrajectory(**{**good, "x": t[:-1]})
    with pytest.raises(TrajectoryError, match="NaN"):
        PoseTrajectory(**{**good, "z": np.where(t > 2, np.nan, t)})
    with pytest.raises(TrajectoryError, match="strictly increasing"):
        PoseTrajectory(**{**good, "t": t[::-1]})
    with pytest.raises(TrajectoryError, match="constant time step"):
        PoseTrajectory(**{**good, "t": t**2})
    with pytest.raises(TrajectoryError, match="at least"):
        PoseTrajectory(**{k: v[:5] for k, v in good.items()})
    with pytest.raises(TrajectoryError, match="1-D"):
        PoseTrajectory(**{**good, "y": np.column_stack([t, t])})
    with pytest.raises(TrajectoryError, match="PoseTrajectory"):
        model.generate(5.0, np.zeros((151, 5)), 0)  # type: ignore[arg-type]


def test_unfitted_model_and_degenerate_demonstrations_are_rejected() -> None:
    with pytest.raises(NotFittedError, match="not fitted"):
        SawingModel().generate(5.0, elliptical_arc(), 0)
    same_label = [Demonstration(d.trajectory, 3.0) for d in make_demonstrations((1, 2))]
    with pytest.raises(ValueError, match="two different"):
        SawingModel().fit(same_label)
    out_of_range = [
        Demonstration(d.trajectory, 11.0 * i) for i, d in enumerate(make_demonstrations((1, 2)))
    ]
    with pytest.raises(ValueError, match="labels must lie"):
        SawingModel().fit(out_of_range)
    with pytest.raises(ValueError, match="at least 2"):
        SawingModel().fit(make_demonstrations((1,)))


def test_csv_loader_round_trip_learns_like_in_memory_demos(tmp_path) -> None:
    demos = make_demonstrations((1, 4, 7, 10), random_state=3)
    lines = ["demo,t,x,y,z,pitch,label"]
    for index, demo in enumerate(demos):
        for row in demo.trajectory.as_array()[::-1]:  # reversed: the loader sorts by time
            lines.append(f"d{index}," + ",".join(repr(float(v)) for v in row) + f",{demo.label}")
    path = tmp_path / "demos.csv"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    loaded = load_demonstrations_csv(path)
    assert [d.label for d in loaded] == [1.0, 4.0, 7.0, 10.0]
    np.testing.assert_allclose(loaded[2].trajectory.as_array(), demos[2].trajectory.as_array())
    np.testing.assert_allclose(
        SawingModel().fit(loaded).label_model_, SawingModel().fit(demos).label_model_
    )


def test_csv_loader_reports_bad_files(tmp_path) -> None:
    path = tmp_path / "bad.csv"
    path.write_text("demo,t,x,y,z\n1,0,0,0,0\n", encoding="utf-8")
    with pytest.raises(TrajectoryError, match="missing CSV columns"):
        load_demonstrations_csv(path)
    path.write_text("demo,t,x,y,z,pitch,label\n1,0,0,0,oops,0,3\n", encoding="utf-8")
    with pytest.raises(TrajectoryError, match="non-numeric"):
        load_demonstrations_csv(path)


def test_thesis_split_is_one_pass_of_the_first_order_filter() -> None:
    """Thesis 6.2.1: one first-order 0.6 Hz Butterworth pass (lags), not forward-backward."""
    from scipy.signal import butter, filtfilt, lfilter, lfilter_zi

    t = np.arange(0, 10, 1 / 30)
    signal = 2.0 + np.sin(2 * np.pi * 0.3 * t) + 0.3 * np.sin(2 * np.pi * 4.0 * t)
    b, a = butter(1, 0.6, fs=30.0)
    assert len(a) == 2  # first order
    nominal, behaviour = split_nominal(signal, 30.0, zero_phase=False)
    np.testing.assert_allclose(nominal, lfilter(b, a, signal, zi=lfilter_zi(b, a) * signal[0])[0])
    np.testing.assert_allclose(nominal + behaviour, signal)
    assert not np.allclose(nominal, filtfilt(b, a, signal), atol=1e-3)
    np.testing.assert_allclose(split_nominal(signal, 30.0)[0], filtfilt(b, a, signal))


def test_thesis_model_maps_rho_to_a1_a2_only() -> None:
    demos = make_demonstrations(random_state=0)
    thesis = SawingModel.thesis().fit(demos)
    assert (thesis.zero_phase, thesis.regress_scale) == (False, False)
    labels = np.array([d.label for d in demos])
    codes = np.array([[k.a1, k.a2, k.c, np.log(k.sigma)] for k in thesis.codes_])
    slopes = np.polyfit(labels, codes[:, :2], 1)[0]
    np.testing.assert_allclose(thesis.label_model_[1, :2], slopes, atol=1e-10)
    np.testing.assert_array_equal(thesis.label_model_[1, 2:], [0.0, 0.0])
    np.testing.assert_allclose(thesis.label_model_[0, 2:], codes[:, 2:].mean(axis=0))
    low, high = thesis.behaviour_parameters(1.0), thesis.behaviour_parameters(7.0)
    assert (low.c, low.sigma) == (high.c, high.sigma)
    assert (low.a1, low.a2) != (high.a1, high.a2)
    # the default (forceskill) model regresses the bias and scale too: a documented departure
    default = SawingModel().fit(demos)
    assert default.label_model_[1, 3] != 0.0
    assert not np.allclose(default.codes_[0].a2, thesis.codes_[0].a2)  # filters differ
