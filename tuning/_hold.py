"""Hold points, for the fault tests only: a run stops at a named phase until the test lets it go.

With `GW_TUNE_TEST_HOLD=PHASE:FILE` in its environment, a run that reaches PHASE creates FILE
and waits while FILE exists; the test waits for FILE, sends its signal or kill into exactly that
phase, and deletes FILE to let the run go on. Without the variable (always, outside the tests)
a hold point is one environment lookup. The phases:

    build        the environments are about to be built (the session is recorded, the search
                 not started: a stop here must still end the session)
    complete-N   the search has just stored the study's N-th complete trial (this process's
                 count), with the trials after it in flight in the evaluators
    block-N      the confirmation race has just stored its block N
"""

from __future__ import annotations

import os
import time
from pathlib import Path

HOLD_VARIABLE = "GW_TUNE_TEST_HOLD"
_POLL = 0.01  # seconds between looks at the file


def hold(phase: str) -> None:
    """Wait here while the test holds `phase` (see the module's docstring)."""
    setting = os.environ.get(HOLD_VARIABLE)
    if not setting:
        return
    wanted, _, path = setting.partition(":")
    if wanted != phase or not path:
        return
    file = Path(path)
    file.touch()
    while file.exists():  # a signal's handler runs (or raises) in here
        time.sleep(_POLL)
