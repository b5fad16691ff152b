"""Test-wide set-up: the application's extensions installed in the runner, BLAS limited to one
thread for the whole session (scoped with threadpoolctl; importing flexrobot changes nothing)."""

import numpy  # noqa: F401  -- threadpoolctl limits the libraries loaded when it is entered
import pythonfmu  # noqa: F401  -- the installed copy first: an FMU loaded in-process before it would
#   put its own embedded copy (no resources/binaries) in sys.modules, and the mock FMUs built
#   with that have no binaries (tests/integration/test_build_after_a_run.py)
import pytest
import scipy.linalg  # noqa: F401  -- scipy's wheels carry their own OpenBLAS
from threadpoolctl import threadpool_limits

import flexrobot.app

flexrobot.app.install()


@pytest.fixture(autouse=True, scope="session")
def _single_blas_thread():
    with threadpool_limits(limits=1, user_api="blas"):
        yield


def pytest_collection_modifyitems(config, items):
    """Tests marked ``slow`` run only with ``FLEXROBOT_SLOW=1`` (as the long runs' docstrings say)."""
    import os

    if os.environ.get("FLEXROBOT_SLOW"):
        return
    skip = pytest.mark.skip(reason="long run: set FLEXROBOT_SLOW=1 (and -m slow)")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)
