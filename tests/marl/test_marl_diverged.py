"""A Q learner whose gradient is not finite stops with one line, as every trainer does."""

import pytest
import torch

from mtsearch.algos import get_algorithm
from mtsearch.algos.partial import TrainingDiverged
from mtsearch.config import EnvConfig
from mtsearch.runs import RunSpec

BUDGET = dict(episodes=8, buffer_size=4, batch_size=2, checkpoints=2, final_episodes=1)


def test_non_finite_gradient_applies_nothing_and_names_the_run():
    env = EnvConfig(n_agents=2, n_targets=2, max_steps=15)
    specs = [RunSpec("qmix", env, BUDGET, 3), RunSpec("qmix", env, BUDGET, 4)]
    algo = get_algorithm("qmix")
    trainer = algo.make_trainer(specs, torch.device("cpu"), None)
    name = next(iter(trainer.learner.params))
    with torch.no_grad():
        trainer.learner.params[name][1] = float("nan")
    before = trainer.learner.params[name][0].clone()
    with pytest.raises(TrainingDiverged) as err:
        trainer.train()
    assert err.value.runs == [1]
    msg = str(err.value)
    assert f"run {specs[1].key} diverged at training episode 1" in msg, msg
    assert "no update applied" in msg and "\n" not in msg
    assert torch.equal(trainer.learner.params[name][0], before)
