"""Improvement events: one run at budget R gives the profile of any budget R' <= R and any T,
equal to a run made with that budget (work clock, same seed)."""
import dataclasses

import numpy as np
import pytest

from metareason_ros.offline.generation.datasets import (DatasetError, GenerateSpec, ReferenceSpec,
                                                        generate, load_dataset)
from metareason_ros.core.planning.profile import profile_from_events

pytestmark = pytest.mark.slow


def _spec(running_time, steps):
    return GenerateSpec(env="two_passages", planner="RRTstar,PRMstar,LazyPRMstar",
                        workspaces=2, runs_per_workspace=1, running_time=running_time,
                        steps=steps, seed=13,
                        reference=ReferenceSpec(("RRTstar",), 1, 0.3, lattice=False))


def test_derived_profiles_equal_runs_of_that_budget(tmp_path):
    long_dir, short_dir = str(tmp_path / "long"), str(tmp_path / "short")
    generate(_spec(1.0, 20), long_dir, workers=1, progress=False)
    generate(_spec(0.5, 10), short_dir, workers=1, progress=False)
    long, short = load_dataset(long_dir), load_dataset(short_dir)
    assert all(e is not None and e[0, 0] == 0.0 for e in long.events[long.ok])
    derived = long.at_budget(0.5, 10)
    assert derived.costs.shape == short.costs.shape
    for planner in ("RRTstar", "PRMstar", "LazyPRMstar"):
        a, b = derived.planner == planner, short.planner == planner
        assert np.array_equal(derived.costs[a], short.costs[b], equal_nan=True), planner
    assert np.array_equal(derived.final_cost, derived.costs[:, -1], equal_nan=True)
    same = long.at_budget(1.0, 20)  # its own grid reproduces what was recorded
    assert np.array_equal(same.costs, long.costs, equal_nan=True)
    with pytest.raises(DatasetError, match="running_time"):
        long.at_budget(2.0)


def test_datasets_without_events_say_so(tmp_path):
    spec = dataclasses.replace(_spec(0.3, 10), planner="RRTstar", workspaces=1, events=False)
    generate(spec, str(tmp_path), workers=1, progress=False)
    ds = load_dataset(str(tmp_path))
    assert all(e is None for e in ds.events)
    with pytest.raises(DatasetError, match="no improvement events"):
        ds.at_budget(0.2)


def test_profile_from_events_holds_each_event_from_its_time_on():
    times = np.array([0.0, 0.12, 0.2])
    costs = np.array([10.0, 8.0, 7.0])
    got = profile_from_events(times, costs, 0.4, 4)  # samples at 0, 0.1, 0.2, 0.3, 0.4
    assert got.tolist() == [10.0, 10.0, 8.0, 7.0, 7.0]  # the sample at 0.2 is before 0.2's
    with pytest.raises(ValueError, match="first solution"):
        profile_from_events(np.array([0.1]), np.array([5.0]), 1.0, 2)
