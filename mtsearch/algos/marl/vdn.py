"""VDN (Sunehag et al. 2018): Q_tot = Σ_i Q_i."""

from mtsearch.algos.marl.mixers import VDNMixer
from mtsearch.algos.marl.trainer import QAlgorithm

ALGORITHM = QAlgorithm("vdn", VDNMixer)
