"""python -m mtsearch and the `mtsearch` script: the command line (mtsearch.cli) as a process.

The process also stops on SIGTERM as on Ctrl-C (training saves its state first, see
mtsearch.interrupts), and ends quietly when the reader of its output goes away
(`mtsearch show results/runs | head -4`), as Unix tools do.
"""

from __future__ import annotations

import os
import signal
import sys

# What a shell reports for a Unix tool whose reader closed the pipe: 128 + SIGPIPE.
CLOSED_PIPE_EXIT = 128 + signal.SIGPIPE


def main() -> int:
    from mtsearch.cli import main as cli_main
    from mtsearch.interrupts import as_interrupt

    try:
        with as_interrupt(signal.SIGTERM):
            code = cli_main()
            sys.stdout.flush()  # a closed pipe shows here at the latest, not at exit
    except BrokenPipeError:
        # The recipe of Python's signal docs: stdout to devnull, so that the interpreter's
        # own flush at exit writes nowhere instead of failing again.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return CLOSED_PIPE_EXIT
    return code


if __name__ == "__main__":
    raise SystemExit(main())
