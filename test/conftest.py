"""Shared fixtures. Every test process that creates a ROS context must set
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and its own ROS_DOMAIN_ID; this file sets both for the
whole test run (a domain id derived from the process id) so nothing leaves the machine."""
import os

import pytest

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))


@pytest.fixture(scope="session")
def two_passage_problem():
    from metareason_ros.core.data.distributions import two_passages

    return two_passages(0)


@pytest.fixture(scope="session")
def two_passage_context(two_passage_problem):
    from metareason_ros.core.planning.planner import PlanningContext

    return PlanningContext(two_passage_problem.workspace)
