"""The PettingZoo face under its clients: SuperSuit's vector env (CleanRL's multi-agent
recipe) and TorchRL's PettingZooWrapper (docs/clients.md)."""

import re
from pathlib import Path

import numpy as np
import pytest

from mtsearch import EnvConfig
from mtsearch.env import COMPONENTS, parallel_env

INFO_KEYS = sorted([f"reward_{c}" for c in COMPONENTS] + ["sensor", "odor", "targets_found"])


def test_supersuit_vector_env_plays_the_envs_own_episodes():
    ss = pytest.importorskip("supersuit")
    cfg = EnvConfig(max_steps=50)
    vec = ss.pettingzoo_env_to_vec_env_v1(parallel_env(cfg))
    # CleanRL's recipe; the copies are pickled (one per env), then seeded seed + k at reset.
    vec = ss.concat_vec_envs_v1(vec, 2, num_cpus=0, base_class="gymnasium")
    assert vec.num_envs == 6 and vec.action_space.n == 3  # per agent, as CleanRL reads it
    assert vec.observation_space.dtype == np.float32
    mine = [parallel_env(cfg) for _ in range(2)]
    obs, infos = vec.reset(seed=7)
    ref = [e.reset(seed=7 + k)[0] for k, e in enumerate(mine)]
    np.testing.assert_array_equal(obs, np.stack([o for r in ref for o in r.values()]))
    assert all(sorted(info) == INFO_KEYS for info in infos)
    rng = np.random.default_rng(0)
    episodes = 0
    for _ in range(300):
        actions = rng.integers(0, 3, 6)
        obs, rewards, term, trunc, infos = vec.step(actions)
        expected_obs, expected_rewards = [], []
        for k, e in enumerate(mine):
            o, r, *_ = e.step({a: actions[3 * k + i] for i, a in enumerate(e.possible_agents)})
            expected_rewards += list(r.values())
            if not e.agents:  # SuperSuit resets a finished env at once, without a seed
                episodes += 1
                o, _ = e.reset()
            expected_obs += list(o.values())
        np.testing.assert_array_equal(obs, np.stack(expected_obs))
        np.testing.assert_array_equal(rewards, np.array(expected_rewards, dtype=np.float32))
        # The step that ends an episode adds SuperSuit's terminal_observation.
        assert all(set(INFO_KEYS) <= set(info) for info in infos)
    assert episodes == 2 * 6  # 300 steps of 50-step episodes in each of the two envs
    vec.close()


# TorchRL warns about any PettingZoo release but the one it was tested with.
@pytest.mark.filterwarnings("ignore:PettingZoo in TorchRL is tested")
def test_torchrl_wrapper_passes_check_env_specs_and_keeps_the_infos():
    pytest.importorskip("torchrl")
    torch = pytest.importorskip("torch")
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper
    from torchrl.envs.utils import check_env_specs

    env = PettingZooWrapper(
        env=parallel_env(EnvConfig(max_steps=40)), return_state=True, use_mask=False, seed=0
    )
    check_env_specs(env)
    assert sorted(env.observation_spec["agent", "info"].keys()) == INFO_KEYS
    assert env.observation_spec["agent", "observation"].dtype == torch.float32
    assert env.observation_spec["state"].dtype == torch.float32
    td = env.rollout(100, break_when_any_done=False)  # two and a half episodes
    assert td.batch_size == (100,)
    nxt = td["next", "agent"]
    assert nxt["observation"].shape == (100, 3, 12)
    comps = sum(nxt["info", f"reward_{c}"] for c in COMPONENTS)
    torch.testing.assert_close(comps, nxt["reward"][..., 0], rtol=0, atol=1e-4)
    found = nxt["info", "targets_found"][:, 0]
    assert found[39] > 0 and (found[:40].diff() >= 0).all()
    done = td["next", "done"][:, 0]
    assert done.nonzero().flatten().tolist() == [39, 79]
    # After each reset the infos start again: no reward terms yet, nothing found.
    assert (td["agent", "info", "targets_found"][[0, 40, 80]] == 0).all()
    assert (td["agent", "info", "reward_find"][[0, 40, 80]] == 0).all()


# Each example of docs/clients.md but BenchMARL's, which needs its own venv.
DOCS = Path(__file__).resolve().parents[2] / "docs" / "clients.md"
EXAMPLES = re.findall(r"```python\n(.*?)```", DOCS.read_text(encoding="utf-8"), re.S)


def test_docs_have_the_three_clients_examples():
    assert [("supersuit" in e, "torchrl" in e, "benchmarl" in e) for e in EXAMPLES] == [
        (True, False, False),
        (False, True, False),
        (False, True, True),
    ]


@pytest.mark.filterwarnings("ignore:PettingZoo in TorchRL is tested")
@pytest.mark.parametrize(
    ("k", "package", "expected"),
    [(0, "supersuit", " episodes, targets found per episode: "), (1, "torchrl", "[250, 3, 12]")],
    ids=["supersuit", "torchrl"],
)
def test_docs_examples_run(k, package, expected, capsys):
    pytest.importorskip(package)
    exec(compile(EXAMPLES[k], f"docs/clients.md example {k + 1}", "exec"), {})
    assert expected in capsys.readouterr().out
