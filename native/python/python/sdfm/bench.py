"""Benchmark helpers measured in this process (scripts/bench.sh): the machine's read bandwidth,
which sets the floor under a decode (weight bytes ÷ bandwidth)."""

from ._loader import load_native

_native = load_native()

__all__ = ["read_bandwidth"]


def read_bandwidth(megabytes=256, runs=3):
    """Best-of-``runs`` memory read bandwidth in bytes/s, summing a ``megabytes`` buffer on all
    of sdfm's threads."""
    return _native.read_bandwidth(int(megabytes), int(runs))
