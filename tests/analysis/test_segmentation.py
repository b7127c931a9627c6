"""Incision segmentation: the reference cohort as a live stream, events, gaps, properties."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from forceskill.analysis.segmentation import (
    IncisionFinished,
    IncisionSegmenter,
    IncisionStarted,
    SegmentationError,
    SegmenterSettings,
    TrialComplete,
    excision_of,
    segment_incisions,
    side_of,
)
from forceskill.reference_data import load_trials

PEAK_N = 4.0  # the cohort is normalised to max 1.0; 4 N is a typical incision force
NOISE_N = 0.02
LEAD_IN = round(SegmenterSettings().pre_onset_s * 30)  # samples kept before the foot


def _cohort_stream(
    profiles: np.ndarray, rng: np.random.Generator, pause_s: tuple[float, float], fs: float = 30.0
) -> tuple[np.ndarray, np.ndarray]:
    """Profiles in newtons separated by pauses of rest noise; returns force and profile starts.

    Parameters
    ----------
    profiles : ndarray, shape (n_incisions, n_samples)
        Normalised reference profiles at ``fs``.
    """
    parts, starts, position = [], [], 0
    for profile in profiles:
        pause = rng.normal(0.0, NOISE_N, round(rng.uniform(*pause_s) * fs))
        parts += [pause, profile * PEAK_N]
        starts.append(position + pause.size)
        position += pause.size + profile.size
    parts.append(rng.normal(0.0, NOISE_N, round(pause_s[1] * fs)))
    return np.concatenate(parts), np.array(starts)


@pytest.fixture(scope="module")
def cohort_segmentation() -> list[tuple[np.ndarray, np.ndarray, np.ndarray, tuple]]:
    """Every reference trial streamed with 2-3 s pauses and segmented with the defaults."""
    rng = np.random.default_rng(20)
    out = []
    for trial in load_trials():
        force, starts = _cohort_stream(trial.profiles, rng, (2.0, 3.0))
        out.append((trial.profiles, force, starts, segment_incisions(force)))
    return out


def test_every_reference_trial_gives_back_its_incisions(cohort_segmentation) -> None:
    for profiles, _, _, incisions in cohort_segmentation:
        assert len(incisions) == len(profiles)
        assert [i.number for i in incisions] == list(range(1, len(profiles) + 1))


def test_windows_are_the_original_profiles_from_onset(cohort_segmentation) -> None:
    shifts = []
    for profiles, force, starts, incisions in cohort_segmentation:
        for profile, start, incision in zip(profiles, starts, incisions, strict=True):
            shift = incision.onset_sequence - start
            assert -LEAD_IN <= shift < profile.size - 120  # never before the lead-in
            assert incision.profile.shape == (120,)
            # Within the original profile the window holds it sample for sample: no cut is
            # zeroed early by a false end.
            inside = slice(max(0, -shift), min(120, profile.size - shift))
            original = profile[max(0, shift) : max(0, shift) + inside.stop - inside.start]
            np.testing.assert_allclose(incision.profile[inside], original * PEAK_N)
            np.testing.assert_allclose(
                incision.profile[: inside.start], force[incision.onset_sequence : start]
            )
            shifts.append(shift)
    # Profiles that open with a slow rise below the thresholds start later; most are close.
    assert abs(np.median(shifts)) <= 1
    assert np.mean(np.abs(shifts) <= 10) >= 0.8


def test_sides_and_excisions_alternate(cohort_segmentation) -> None:
    incisions = cohort_segmentation[1][3]
    assert [i.side for i in incisions[:4]] == ["upper", "lower", "upper", "lower"]
    assert [i.excision for i in incisions] == [1, 1, 2, 2, 3, 3, 4, 4, 5, 5, 6, 6]
    assert [side_of(n) for n in (1, 2, 11, 12)] == ["upper", "lower", "upper", "lower"]
    assert [excision_of(n) for n in (1, 2, 3, 12)] == [1, 1, 2, 6]


def test_online_events_complete_the_trial(cohort_segmentation) -> None:
    profiles, force, _, batch = cohort_segmentation[1]
    assert len(profiles) == 12
    segmenter = IncisionSegmenter()
    events = []
    for chunk in np.array_split(force, 97):
        events += segmenter.push(chunk)
    started = [e for e in events if isinstance(e, IncisionStarted)]
    finished = [e.incision for e in events if isinstance(e, IncisionFinished)]
    assert isinstance(events[-1], TrialComplete)
    assert len(started) == len(finished) == 12
    assert [e.onset_sequence for e in started] == [i.onset_sequence for i in batch]
    for online, offline in zip(finished, batch, strict=True):
        np.testing.assert_array_equal(online.profile, offline.profile)
    assert segmenter.complete
    ignored = segmenter.ignored_samples  # the rest after the 12th cut
    assert segmenter.push(np.full(100, 3.0)) == []
    assert segmenter.ignored_samples == ignored + 100


def test_works_at_1khz_with_thresholds_in_seconds() -> None:
    trial = load_trials()[1]
    rng = np.random.default_rng(4)
    t30 = np.arange(180) / 30.0
    t1k = np.arange(0, 180 / 30.0, 1e-3)
    resampled = np.array([np.interp(t1k, t30, p) for p in trial.profiles])
    force, starts = _cohort_stream(resampled, rng, (2.0, 3.0), fs=1000.0)
    config = SegmenterSettings(sample_rate_hz=1000.0, window_samples=4000)
    incisions = segment_incisions(force, config)
    assert len(incisions) == 12
    onsets = np.array([i.onset_sequence for i in incisions])
    assert np.median(np.abs(onsets - starts)) <= 4 * 1000 / 30


def test_interruption_shorter_than_end_min_keeps_the_cut_whole() -> None:
    cut = np.full(60, 3.0)
    rest = np.zeros(round(1.4 * 30))
    force = np.concatenate([np.zeros(30), cut, rest, cut, np.zeros(60)])
    (incision,) = segment_incisions(force)
    assert incision.duration_s == pytest.approx((LEAD_IN + 60 + rest.size + 60) / 30)
    longer = np.concatenate([np.zeros(30), cut, np.zeros(round(1.6 * 30)), cut, np.zeros(60)])
    assert len(segment_incisions(longer)) == 2


def test_short_incision_is_padded_with_zeros_and_long_one_truncated() -> None:
    force = np.concatenate([np.zeros(30), np.full(20, 2.0), np.zeros(60), np.full(200, 2.0)])
    first, second = segment_incisions(force)
    end_samples = SegmenterSettings().samples(1.5)
    assert first.onset_sequence == 30 - LEAD_IN
    assert first.end_sequence == 49
    np.testing.assert_array_equal(first.profile[LEAD_IN : LEAD_IN + 20], 2.0)
    assert not first.profile[LEAD_IN + 20 + end_samples :].any()
    assert not first.truncated
    assert second.truncated
    assert second.duration_s == pytest.approx((LEAD_IN + 200) / 30)  # closed by finish()


def test_incisions_per_trial_and_window_are_configurable() -> None:
    cut = np.concatenate([np.full(40, 2.0), np.zeros(60)])
    config = SegmenterSettings(incisions_per_trial=3, window_samples=50)
    segmenter = IncisionSegmenter(config)
    events = segmenter.push(np.tile(cut, 5))
    incisions = segmenter.incisions
    assert len(incisions) == 3
    assert all(i.profile.shape == (50,) for i in incisions)
    complete = [e for e in events if isinstance(e, TrialComplete)]
    assert len(complete) == 1
    assert complete[0].incisions == incisions
    segmenter.reset()
    assert segmenter.incisions == ()
    assert not segmenter.complete


def test_sequence_gaps_are_interpolated_and_duplicates_ignored() -> None:
    force = np.concatenate([np.zeros(30), np.full(40, 2.0), np.zeros(60)])
    sequence = np.arange(force.size) + 1000
    keep = np.ones(force.size, dtype=bool)
    keep[40:45] = False  # five samples dropped inside the cut
    segmenter = IncisionSegmenter()
    segmenter.push(force[keep][:50], sequence[keep][:50])
    segmenter.push(force[keep][45:], sequence[keep][45:])  # five samples sent twice
    (incision,) = segmenter.incisions
    assert incision.onset_sequence == 1030 - LEAD_IN
    assert incision.filled_samples == 5
    assert segmenter.ignored_samples == 5
    np.testing.assert_array_equal(incision.profile[LEAD_IN : LEAD_IN + 40], 2.0)


def test_a_long_gap_ends_the_open_incision() -> None:
    segmenter = IncisionSegmenter()
    events = segmenter.push(np.concatenate([np.zeros(30), np.full(40, 2.0)]))
    assert segmenter.active
    events += segmenter.push([2.0, 0.0], sequence=[70 + 300, 371])
    finished = [e.incision for e in events if isinstance(e, IncisionFinished)]
    assert len(finished) == 1
    assert finished[0].end_sequence == 69
    assert not segmenter.active


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"onset_n": 0.1, "end_n": 0.2}, "must exceed end_n"),
        ({"sample_rate_hz": -30.0}, "sample_rate_hz"),
        ({"end_min_s": np.inf}, "end_min_s"),
        ({"window_samples": 0}, "window_samples"),
        ({"incisions_per_trial": 2.5}, "incisions_per_trial"),
    ],
)
def test_bad_settings_are_rejected(kwargs: dict, message: str) -> None:
    with pytest.raises(SegmentationError, match=message):
        SegmenterSettings(**kwargs)


def test_bad_samples_are_rejected() -> None:
    segmenter = IncisionSegmenter()
    with pytest.raises(SegmentationError, match="NaN"):
        segmenter.push([0.0, np.nan])
    with pytest.raises(SegmentationError, match="sequence must be integers"):
        segmenter.push([0.0, 1.0], sequence=[0.5, 1.5])
    with pytest.raises(SegmentationError, match="shaped like"):
        segmenter.push([0.0, 1.0], sequence=[1])


@settings(max_examples=150, deadline=None)
@given(
    values=st.lists(
        st.floats(min_value=-3.0, max_value=6.0, allow_nan=False), min_size=0, max_size=400
    ),
    cuts=st.lists(st.integers(min_value=1, max_value=50), max_size=20),
    onset=st.floats(min_value=0.2, max_value=3.0),
    end_fraction=st.floats(min_value=0.05, max_value=0.95),
    onset_min=st.integers(min_value=1, max_value=4),
    end_min=st.integers(min_value=1, max_value=8),
    window=st.integers(min_value=1, max_value=30),
    per_trial=st.integers(min_value=1, max_value=6),
    pre=st.integers(min_value=0, max_value=3),
)
def test_segmenter_on_random_streams(
    values, cuts, onset, end_fraction, onset_min, end_min, window, per_trial, pre
) -> None:
    config = SegmenterSettings(
        sample_rate_hz=10.0,
        onset_n=onset,
        end_n=onset * end_fraction,
        onset_min_s=onset_min / 10,
        end_min_s=end_min / 10,
        pre_onset_s=pre / 10,
        window_samples=window,
        incisions_per_trial=per_trial,
    )
    force = np.array(values)
    segmenter = IncisionSegmenter(config)
    events = []
    edges = [*np.unique(np.clip(np.cumsum([0, *cuts]), 0, force.size)).tolist(), force.size]
    for a, b in itertools.pairwise(edges):
        events += segmenter.push(force[a:b])
    events += segmenter.finish()
    incisions = segmenter.incisions
    assert len(incisions) <= per_trial
    assert [i.number for i in incisions] == list(range(1, len(incisions) + 1))
    for incision in incisions:
        assert incision.profile.shape == (window,)
        assert 0 <= incision.onset_sequence <= incision.end_sequence < max(force.size, 1)
    for before, after in itertools.pairwise(incisions):
        assert after.onset_sequence > before.end_sequence
    # Events strictly alternate Started / Finished per number, TrialComplete last if at all.
    kinds = [type(e).__name__ for e in events]
    expected = ["IncisionStarted", "IncisionFinished"] * len(incisions)
    assert kinds == expected + (["TrialComplete"] if len(incisions) == per_trial else [])
    batch = segment_incisions(force, config)
    assert [i.onset_sequence for i in batch] == [i.onset_sequence for i in incisions]


@settings(max_examples=100, deadline=None)
@given(
    samples=st.lists(
        st.tuples(
            st.floats(min_value=-3.0, max_value=6.0, allow_nan=False),
            st.sampled_from([0, 1, 1, 1, 1, 2, 5, 40]),  # 0 resends the last number
        ),
        max_size=300,
    ),
    chunk=st.integers(min_value=1, max_value=40),
)
def test_segmenter_on_random_sequence_numbers(samples, chunk) -> None:
    config = SegmenterSettings(sample_rate_hz=10.0, window_samples=12, incisions_per_trial=4)
    force = np.array([v for v, _ in samples], dtype=float)
    sequence = np.cumsum([step for _, step in samples], dtype=np.int64)
    segmenter = IncisionSegmenter(config)
    for start in range(0, force.size, chunk):
        segmenter.push(force[start : start + chunk], sequence[start : start + chunk])
    segmenter.finish()
    incisions = segmenter.incisions
    for incision in incisions:
        assert incision.profile.shape == (12,)
        assert 0 <= incision.filled_samples <= 12
        assert sequence[0] <= incision.onset_sequence <= incision.end_sequence <= sequence[-1]
    for before, after in itertools.pairwise(incisions):
        assert after.onset_sequence > before.end_sequence
