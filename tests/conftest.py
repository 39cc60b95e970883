"""Hypothesis runs derandomised everywhere (issue 21): the examples a property test draws are a
fixed function of the test, so a failure seen in CI, locally or by tools/mutation.sh is seen again
on every run, and a wrong number that only some random draws expose cannot pass one run and fail
the next. The profile is loaded always, not only when a CI variable is set: the CI entry point
(.ci/run) sets none, and the mutation check must see the same examples as CI.
``HYPOTHESIS_PROFILE=explore`` draws fresh random examples (more of them) to hunt for new failures.
"""

import os

import pytest
from hypothesis import HealthCheck, settings

settings.register_profile("fixed", derandomize=True, database=None, deadline=None,
                          print_blob=True)
settings.register_profile("explore", derandomize=False, deadline=None, max_examples=500,
                          suppress_health_check=[HealthCheck.too_slow])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "fixed"))


@pytest.fixture
def restore_detect_kernel():
    """Tests that switch the detector's compiled kernel (companion.detect.stats.KERNEL) on and
    off leave the choice as they found it."""
    from companion.detect import stats

    prev = stats.KERNEL.on
    yield
    if stats.KERNEL.available:
        stats.KERNEL.use(prev)
