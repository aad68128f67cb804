"""Shared fixtures. Every test process that creates a ROS context must set
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and its own ROS_DOMAIN_ID; this file sets both for the
whole test run (a domain id derived from the process id) so nothing leaves the machine."""
import atexit
import os
import shutil
import tempfile

import pytest

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))
# the offline tools' on-disk caches (footprint routes): one of the run's own, so that no result
# of a test depends on what an earlier run or the user's commands left in ~/.cache
os.environ["METAREASON_CACHE_DIR"] = tempfile.mkdtemp(prefix="metareason-cache-")
atexit.register(shutil.rmtree, os.environ["METAREASON_CACHE_DIR"], True)


@pytest.fixture(scope="session")
def two_passage_problem():
    from metareason_ros.core.data.distributions import two_passages

    return two_passages(0)


@pytest.fixture(scope="session")
def two_passage_context(two_passage_problem):
    from metareason_ros.core.planning.planner import PlanningContext

    return PlanningContext(two_passage_problem.workspace)
