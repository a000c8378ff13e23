"""IQL (Tampuu et al. 2017): independent Q-learners on the team reward, no mixer."""

from mtsearch.algos.marl.mixers import NoMixer
from mtsearch.algos.marl.trainer import QAlgorithm

ALGORITHM = QAlgorithm("iql", NoMixer)
