"""Paper §4 (improved REINFORCE) and §5.4 (baselines); look algorithms up by name."""

from mtsearch.algos.registry import ALGORITHMS, get_algorithm

__all__ = ["ALGORITHMS", "get_algorithm"]
