"""Worker process of ``memmo build-library`` (``python -m memmo.worker``).

Reads its configuration and task lines on stdin and answers with binary frames on the
original stdout; anything else printed to stdout (OMPL's log) goes to stderr instead, so it
cannot corrupt the frame stream. Leaves through ``os._exit`` (no nanobind leak report).
"""

import os
import sys


def main():
    sys.stdout.flush()
    frames = os.dup(1)
    os.dup2(2, 1)
    from . import _core

    try:
        code = _core.library_worker(frames)
    except KeyboardInterrupt:  # the run is being interrupted: not a failure of the task
        code = 130
    except BaseException as exc:  # the builder records the lost task
        print(f"memmo worker: {exc!r}", file=sys.stderr)
        code = 1
    sys.stderr.flush()
    os._exit(code)


if __name__ == "__main__":
    main()
