"""IQL (Tampuu et al. 2017): independent Q-learners on the team reward, no mixer."""

from mtsearch.algos.marl.config import QConfig
from mtsearch.algos.marl.learner import QAlgorithm
from mtsearch.algos.marl.mixers import NoMixer

ALGORITHM = QAlgorithm("iql", QConfig, NoMixer)
