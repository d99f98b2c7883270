"""Console entry point of the ``memmo`` command (the command line itself is Rust)."""

import sys

from . import _core


def main(argv=None):
    argv = list(sys.argv if argv is None else argv)
    argv[0] = "memmo"
    sys.stdout.flush()
    code = _core.cli_main(argv)
    sys.stdout.flush()
    return code


if __name__ == "__main__":
    sys.exit(main())
