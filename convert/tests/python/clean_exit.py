"""How the LeRobot check scripts end: print the result, flush, and leave without Python's
interpreter teardown.

pyarrow's dataset scanners (which `datasets`, and so LeRobot, read parquet through) can leave
background threads that are collected during that teardown after Arrow's own runtime is gone;
the process then aborts with "terminate called without an active exception" although every
check has run and its result is printed (apache/arrow#45214, huggingface/datasets#7566). It
happens rarely and only under load, so a test would fail by chance. The scripts' results are
complete when these functions are called; skipping the teardown loses nothing.
"""
import os
import sys


def finish(line):
    """Prints `line` (the script's result) on standard output and exits with status 0."""
    print(line, flush=True)
    sys.stderr.flush()
    os._exit(0)


def fail(msg):
    """Prints `MISMATCH: msg` on standard error and exits with status 1."""
    sys.stdout.flush()
    print(f"MISMATCH: {msg}", file=sys.stderr, flush=True)
    os._exit(1)
