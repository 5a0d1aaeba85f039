"""Test isolation for every test of the package.

At import time, before any test can call rclpy.init(), this sets in ``os.environ`` (so that every
subprocess a test starts inherits it):

- ``ROS_DOMAIN_ID``: ``OCTO_TEST_DOMAIN_ID`` if set (0..232), else a domain in 1..101 derived from
  the pid and reserved with a lock file in the temp directory, so that concurrent pytest runs (and
  pytest-xdist workers) on one machine get different domains and cannot hear each other.
- ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and an empty ``ROS_STATIC_PEERS``: discovery stays
  on this machine.
- the repository root at the front of ``PYTHONPATH``, so that ``python -m octo_ros...`` in a
  subprocess imports this work tree even when the package is not installed.

Fixtures: ``ros_context`` (a fresh rclpy Context per test: init ~0.1 ms, first node ~7 ms, so
per-test isolation is cheap), ``ros_domain_id``, ``ros_subprocess_env``.
"""

from __future__ import annotations

import fcntl
import os
import tempfile
from pathlib import Path

import pytest

_REPO_ROOT = Path(__file__).resolve().parents[1]
_DOMAIN_LOCK = None  # open file holding this process's domain reservation (kept for its lifetime)


def _pick_domain_id() -> int:
    """``OCTO_TEST_DOMAIN_ID``, or the first free domain in 1..101 starting at one derived from the pid."""
    global _DOMAIN_LOCK
    given = os.environ.get("OCTO_TEST_DOMAIN_ID", "").strip()
    if given:
        if not given.isdigit() or not 0 <= int(given) <= 232:
            raise pytest.UsageError(f"OCTO_TEST_DOMAIN_ID={given!r} is not a ROS domain id in 0..232")
        return int(given)
    start = os.getpid() % 101
    for i in range(101):
        domain = 1 + (start + i) % 101
        lock = open(Path(tempfile.gettempdir()) / f"octo_ros_test_domain_{domain}.lock", "w")
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            lock.close()
            continue
        _DOMAIN_LOCK = lock
        return domain
    return 1 + start


DOMAIN_ID = _pick_domain_id()
os.environ["ROS_DOMAIN_ID"] = str(DOMAIN_ID)
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ["ROS_STATIC_PEERS"] = ""
os.environ.pop("ROS_LOCALHOST_ONLY", None)  # deprecated in Jazzy; would conflict with the range
os.environ["PYTHONPATH"] = os.pathsep.join(
    [str(_REPO_ROOT)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p and p != str(_REPO_ROOT)]
)


def pytest_report_header(config):
    return f"octo_ros: ROS_DOMAIN_ID={DOMAIN_ID}, ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST"


@pytest.fixture
def ros_domain_id() -> int:
    """The ROS domain id of this test run."""
    return DOMAIN_ID


@pytest.fixture
def ros_subprocess_env() -> dict:
    """A copy of the environment for subprocesses (same domain, discovery range and PYTHONPATH)."""
    return dict(os.environ)


@pytest.fixture
def ros_context():
    """A fresh, initialised rclpy Context for one test, shut down afterwards.

    Pass it on: ``Node(name, context=ros_context)``, ``SingleThreadedExecutor(context=ros_context)``.
    After the shutdown a leftover node can still be destroyed (or garbage-collected) safely, but
    its publishers raise RCLError; destroy nodes in the test when their order matters.
    """
    rclpy = pytest.importorskip("rclpy")
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=DOMAIN_ID)
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)
