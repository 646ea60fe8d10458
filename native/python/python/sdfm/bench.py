"""Benchmark helpers measured in this process (scripts/bench.sh): the machine's read bandwidth,
which sets the floor under a decode (weight bytes ÷ bandwidth)."""

from ._loader import load_native

_native = load_native()

__all__ = ["read_bandwidth"]


def read_bandwidth(megabytes: int = 256, runs: int = 3) -> float:
    """Best-of-``runs`` memory read bandwidth in bytes/s, summing a ``megabytes`` buffer on all
    of sdfm's threads."""
    return _native.read_bandwidth(megabytes=int(megabytes), runs=int(runs))
