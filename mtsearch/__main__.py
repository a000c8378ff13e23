"""python -m mtsearch and the `mtsearch` script: the command line (mtsearch.cli) as a process.

The process also stops on SIGTERM as on Ctrl-C (training saves its state first, see
mtsearch.interrupts).
"""

from __future__ import annotations

import signal


def main() -> int:
    from mtsearch.cli import main as cli_main
    from mtsearch.interrupts import as_interrupt

    with as_interrupt(signal.SIGTERM):
        return cli_main()


if __name__ == "__main__":
    raise SystemExit(main())
