"""A key-frame task that kills its own worker process, as the OOM killer would.

Lives in a module of its own so that the pool's workers, which import tasks by name,
find it (tests/ is on their sys.path as on the parent's).
"""

import os
import signal
import time

from vitrail import _animate

#: A frame whose first pixel has this value is the one the worker dies on.
MARK = 251


def optimize_or_die(image, sites, params):
    if int(image.reshape(-1)[0]) == MARK:
        time.sleep(1.0)  # usually lets the first frames be written first; either way works
        os.kill(os.getpid(), signal.SIGKILL)
    return _animate.optimize_key_frame(image, sites, params)
