"""QTRAN-base (Son et al. 2019): joint Q and V networks; TD + λ_opt·L_opt + λ_nopt·L_nopt."""

from mtsearch.algos.marl.mixers import QTranBase
from mtsearch.algos.marl.trainer import QAlgorithm

ALGORITHM = QAlgorithm("qtran", QTranBase)
