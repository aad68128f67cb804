"""Profile maths on hand-computed examples."""
import numpy as np

from metareason_ros.core.planning.profile import (features, normalised_time, oracle_stop, quality,
                                                  utility)


def test_quality_normalises_clips_and_floors():
    costs = np.array([10.0, 8.0, 7.05, 6.0, np.nan])
    q = quality(costs, worst=10.0, optimal=7.0, levels=None)
    assert np.allclose(q[:4], [0.0, 2 / 3, 2.95 / 3, 1.0])  # 6 < optimum: clipped to 1
    assert np.isnan(q[4])
    qd = quality(costs, worst=10.0, optimal=7.0, levels=30)
    assert np.allclose(qd[:4], [0.0, 20 / 30, 29 / 30, 1.0])
    # Vectorised over profiles, each with its own worst and optimum.
    many = quality(np.array([[4.0, 3.0], [9.0, 6.0]]), worst=[4.0, 9.0], optimal=[2.0, 6.0],
                   levels=None)
    assert np.allclose(many, [[0.0, 0.5], [0.0, 1.0]])
    assert np.allclose(quality([5.0, 5.0], 5.0, 5.0), [1.0, 1.0])  # already optimal


def test_utility_and_oracle():
    q = np.array([0.0, 0.5, 0.6, 0.6, 1.0])
    t = normalised_time(4)
    assert np.allclose(t, [0, 0.25, 0.5, 0.75, 1.0])
    assert np.allclose(utility(q, t, 0.8), 0.8 * q - 0.2 * t)
    # U at w=0.8: [0, .35, .38, .33, .6] -> stop at the end; at w=0.5: [0, .125, .05, ...] -> 1
    assert oracle_stop(q, 0.8) == 4
    assert oracle_stop(q, 0.5) == 1
    assert oracle_stop(np.array([q, q]), 0.5).tolist() == [1, 1]
    assert oracle_stop(q, 0.0) == 0  # time is all that matters: stop at once


def test_features_match_hand_computation():
    q = np.array([0.0, 0.0, 0.5, 0.5, 0.5, 0.8])
    f = features(q)
    T = 5
    assert np.allclose(f["q_prev"], [0.0, 0.0, 0.0, 0.5, 0.5, 0.5])
    assert np.allclose(f["slope"], [0.0, 0.0, 0.5 * T, 0.0, 0.0, 0.3 * T])
    assert f["flatness"].tolist() == [0, 1, 0, 1, 2, 0]
    assert np.allclose(f["t"], np.arange(6) / 5)
    batch = features(np.array([q, q[::-1]]))
    assert batch["flatness"][1].tolist() == [0, 0, 1, 2, 0, 1]
