"""What a command checks before any work: the torch device, the Dask scheduler, a folder it
will write to; each failure is argparse's one-line error naming the flag."""

from __future__ import annotations

import argparse
import socket
import tempfile
import urllib.parse
from pathlib import Path

# Dask's own connect waits 30 s and ends in a traceback; a plain TCP dial answers sooner.
SCHEDULER_TIMEOUT_S = 3.0
DIALED_SCHEMES = ("tcp", "tls", "ws", "wss")  # inproc and ucx: nothing to dial from here
DASK_PORT = 8786


def device(text: str) -> str:
    """A torch device this machine has, checked before any work (cuda:7 on a 1-GPU box)."""
    if text == "cpu":
        return text  # no torch import for the default
    import torch

    try:
        dev = torch.device(text)
    except RuntimeError:
        dev = None
    n = torch.cuda.device_count() if torch.cuda.is_available() else 0
    if dev is not None and dev.type == "cpu":
        return text
    if dev is not None and dev.type == "cuda" and n and (dev.index or 0) < n:
        return text
    if not n:
        raise argparse.ArgumentTypeError(f"{text!r} is invalid: no CUDA device here; allowed cpu")
    allowed = ", ".join(["cpu", "cuda", *(f"cuda:{k}" for k in range(n))])
    raise argparse.ArgumentTypeError(f"{text!r} is invalid: allowed {allowed}")


def check_writable(parser: argparse.ArgumentParser, flag: str, folder: Path) -> None:
    """Create the folder and write a probe file in it, so a bad path fails before training
    rather than when the first run is saved."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".write-probe-"):
            pass
    except OSError as err:
        parser.error(f"argument {flag}: {folder} is not a writable folder ({err.strerror or err})")


def check_scheduler(parser: argparse.ArgumentParser, given: str | None) -> None:
    """--scheduler (else $MTSEARCH_SCHEDULER) well formed and answering, before any work."""
    from mtsearch.experiments.executor import SCHEDULER_ENV, scheduler_address

    flag = "--scheduler" if given else "$" + SCHEDULER_ENV
    try:
        address = scheduler_address(given)
    except ValueError as err:
        parser.error(f"argument {flag}: {str(err).split(' = ', 1)[-1]}")
    if address is None or address.partition("://")[0] not in DIALED_SCHEMES:
        return
    tried = address.partition("://")[2]
    try:
        parts = urllib.parse.urlsplit("//" + tried)
        tried = f"{parts.hostname}:{parts.port or DASK_PORT}"
        socket.create_connection(
            (parts.hostname, parts.port or DASK_PORT), timeout=SCHEDULER_TIMEOUT_S
        ).close()
    except (OSError, ValueError) as err:
        reason = getattr(err, "strerror", None) or str(err) or type(err).__name__
        parser.error(
            f"argument {flag}: {address} is unreachable (tried {tried} for up to "
            f"{SCHEDULER_TIMEOUT_S:g} s: {reason})"
        )
