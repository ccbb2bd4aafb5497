"""Joint rows from RLlib episodes are time-aligned, and the buffer keeps them intact."""

import numpy as np
import pytest
from roma_helpers import TINY

from rllib_roma import RoMAConfig
from rllib_roma.algorithms.roma.data.joint_episodes import EpisodeAssembler, episode_to_rows
from rllib_roma.algorithms.roma.data.joint_replay_buffer import JointReplayBuffer


def _runner(env_config):
    from ray.rllib.env.multi_agent_env_runner import MultiAgentEnvRunner

    cfg = (RoMAConfig().environment("finding_home", env_config=env_config)
           .env_runners(num_env_runners=0, num_envs_per_env_runner=2).training(**TINY)
           .with_agent_policies())                    # what the algorithm builds from
    cfg.validate()
    # RoMA's environment() hands an env schedule to the algorithm's driver; this bare
    # runner (random actions, no algorithm) lets the envs apply it themselves.
    if cfg.agent_schedule is not None:
        cfg.env_config = {**cfg.env_config, "schedule": cfg.agent_schedule}
    return MultiAgentEnvRunner(config=cfg), cfg


def test_rows_are_time_aligned_across_chunks_joins_and_leaves():
    env_config = {"schedule": [{"at_episode": 1, "at_step": 5, "join": {"red": 1}},
                               {"at_episode": 1, "at_step": 9, "leave": ["green_0"]}]}
    runner, cfg = _runner(env_config)
    slot_index = cfg.roma_model_config()["slot_index"]
    assembler = EpisodeAssembler()
    done = []
    for _ in range(6):                              # chunks of 20 steps: episodes span calls
        done += assembler.add(runner.sample(num_timesteps=20, random_actions=True))
    assert len(done) >= 2
    joined_mid = left_mid = 0
    for ep in done:
        rows = episode_to_rows(ep, slot_index)
        assert len(rows) == len(ep) == 25
        for t in range(len(rows) - 1):
            now, nxt = rows[t], rows[t + 1]
            for j, s in enumerate(now["slots"]):
                if now["next_present"][j] and s in nxt["slots"]:
                    k = list(nxt["slots"]).index(s)
                    np.testing.assert_array_equal(now["next_tokens"][j], nxt["obs_tokens"][k])
        # Rewards are the env's (Finding Home: shared, so equal within a row).
        for r in rows:
            assert np.allclose(r["rewards"], r["rewards"][0])
        red2 = [t for t, r in enumerate(rows) if slot_index["red_2"] in r["slots"]]
        if red2 and red2[0] > 0:                     # the episode it joined, after 5 steps
            assert red2[0] == 6
            joined_mid += 1
        green0 = [t for t, r in enumerate(rows) if slot_index["green_0"] in r["slots"]]
        if green0 and green0[-1] < 24:               # left after 9 steps
            j = list(rows[green0[-1]]["slots"]).index(slot_index["green_0"])
            assert green0[-1] == 9
            assert rows[9]["terminated"][j] and not rows[9]["next_present"][j]
            left_mid += 1
    assert joined_mid == 2 and left_mid == 2          # the schedule runs in both env copies
    # Truncated agents bootstrap (RLlib marks them terminated too; we must not).
    last_row = episode_to_rows(done[0], slot_index)[-1]
    assert not last_row["terminated"].any() and last_row["next_present"].all()
    runner.stop()


def test_buffer_roundtrip_widening_and_capacity():
    buf = JointReplayBuffer(capacity=3, num_agent_slots=4, num_tokens=6, token_dim=2, seed=0)

    def row(slots, value):
        n = len(slots)
        tok = np.zeros((n, 6, 2), np.float32)
        mask = np.zeros((n, 6), bool)
        mask[:, list(slots) + [4, 5]] = True
        tok[:, list(slots)] = value
        return {"slots": np.array(slots), "obs_tokens": tok, "obs_mask": mask,
                "next_tokens": tok + 1, "next_mask": mask, "actions": np.arange(n),
                "rewards": np.full(n, value, np.float32), "terminated": np.zeros(n, bool),
                "next_present": np.ones(n, bool)}

    buf.add_rows([row([0, 1], 1.0)])
    assert buf.width == 2 and buf.token_cols.tolist() == [0, 1, 4, 5]
    buf.add_rows([row([0, 1, 3], 2.0)])             # a new slot and a wider row
    assert buf.width == 3 and buf.token_cols.tolist() == [0, 1, 3, 4, 5]
    samples = [buf.sample(3) for _ in range(20)]
    b = {k: np.concatenate([x[k] for x in samples]) for k in samples[0]}
    first = b["rewards"][:, 0] == 1.0
    assert (b["agent_slot"][first] == [0, 1, -1]).all()
    assert (b["obs_tokens"][first][:, 0, 2] == 0).all()   # slot-3 column added as empty
    assert (b["token_slot"][0] == [0, 1, 3, -1, -1]).all()
    buf.add_rows([row([2], 3.0), row([2], 4.0)])    # ring: the oldest row goes
    assert len(buf) == 3
    assert all(1.0 not in buf.sample(3)["rewards"][:, 0] for _ in range(20))
    with pytest.raises(ValueError, match="batch size 4 is larger than the replay capacity 3"):
        buf.sample(4)
