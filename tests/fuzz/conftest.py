"""The fuzz suite's budget: bounded in ``.ci/run``, longer with ``SWARMFIELD_FUZZ=long``.

Every fuzz test takes its example count from the active hypothesis profile, so one variable sets
the whole suite's length: ``ci`` (the default) keeps the suite to seconds on 2 cores, ``long`` is
for a soak run (``bash .ci/run --fuzz-long``). A failure hypothesis finds is kept as an explicit
regression test (``@example`` or a plain test beside the property), not only in its database.
"""

from __future__ import annotations

import os

from hypothesis import HealthCheck, settings

settings.register_profile(
    "ci", max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True
)
settings.register_profile("long", max_examples=20_000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("long" if os.environ.get("SWARMFIELD_FUZZ") == "long" else "ci")
