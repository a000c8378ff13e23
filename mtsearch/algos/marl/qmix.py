"""QMIX (Rashid et al. 2018/2020): monotonic hypernetwork mixer over the global state."""

from mtsearch.algos.marl.mixers import QMixer
from mtsearch.algos.marl.trainer import QAlgorithm

ALGORITHM = QAlgorithm("qmix", QMixer)
