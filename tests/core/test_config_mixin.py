"""Every config class shares one to_dict / from_dict / replace and one error path."""

import pytest

from mtsearch.algos.heuristics_config import HeuristicConfig
from mtsearch.algos.mappo_config import MappoConfig
from mtsearch.algos.marl.config import MavenConfig, QConfig, QMixConfig, QTranConfig
from mtsearch.algos.reinforce_config import PlainReinforceConfig, ReinforceConfig
from mtsearch.config import EnvConfig
from mtsearch.config_mixin import ConfigMixin

CLASSES = (
    EnvConfig,
    ReinforceConfig,
    PlainReinforceConfig,
    QConfig,
    QMixConfig,
    QTranConfig,
    MavenConfig,
    MappoConfig,
    HeuristicConfig,
)


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: c.__name__)
def test_round_trip_and_one_error_path(cls):
    assert issubclass(cls, ConfigMixin)
    cfg = cls()
    assert cls.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValueError, match=rf"^{cls.__name__}\.from_dict = \[1\] is invalid"):
        cls.from_dict([1])
    with pytest.raises(ValueError, match=rf"^{cls.__name__}: unknown key\(s\) nope"):
        cls.from_dict({**cfg.to_dict(), "nope": 1})


def test_readings_at_default_stay_out_and_tuples_become_lists():
    d = EnvConfig().to_dict()
    assert "boundary" not in d
    assert EnvConfig(boundary="reflect").to_dict()["boundary"] == "reflect"
    assert isinstance(d["yaw_actions_deg"], list)
    assert ReinforceConfig().replace(lr=0.5).lr == 0.5
