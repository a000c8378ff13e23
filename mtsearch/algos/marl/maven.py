"""MAVEN (Mahajan et al. 2019): uniform latent z per episode, hypernetwork agent head,
z-conditioned QMIX mixer, and a discriminator trained with the mutual-information loss."""

from mtsearch.algos.marl.mixers import MavenMixer
from mtsearch.algos.marl.trainer import QAlgorithm

ALGORITHM = QAlgorithm("maven", MavenMixer, noise=True)
