"""RoMA's settings table: the builder methods take exactly its names, validate() checks each
one and changes nothing, docs/settings.md is made from it, and the builders do what
validate() used to rewrite (the env's schedule, the callback order)."""

import inspect
from pathlib import Path

import pytest
from ray.rllib.callbacks.callbacks import RLlibCallback

from rllib_roma import MAACConfig, MATD3AttentionConfig, RoMAConfig
from rllib_roma.algorithms.maac.maac import MAAC_SETTINGS
from rllib_roma.algorithms.roma.roma_settings import DYNAMIC_AGENTS_SETTINGS, TRAINING_SETTINGS
from rllib_roma.algorithms.roma.roster.dynamic_agents_callback import DynamicAgentsCallback
from rllib_roma.algorithms.settings_doc import settings_markdown

FH = {"num_green": 1, "num_red": 1}


def keyword_names(method) -> set[str]:
    return {p.name for p in inspect.signature(method).parameters.values()
            if p.kind is inspect.Parameter.KEYWORD_ONLY}


@pytest.mark.parametrize("method,settings", [
    (RoMAConfig.training, TRAINING_SETTINGS),
    (RoMAConfig.dynamic_agents, DYNAMIC_AGENTS_SETTINGS),
    (MAACConfig.training, MAAC_SETTINGS),
])
def test_the_builder_methods_take_the_tables_names_and_document_each(method, settings):
    assert keyword_names(method) == {s.name for s in settings}
    assert all(f"    {s.name}: " in method.__doc__ for s in settings)


def test_the_defaults_come_from_the_table():
    config = RoMAConfig()
    assert {s.name: getattr(config, s.name) for s in TRAINING_SETTINGS + DYNAMIC_AGENTS_SETTINGS} \
        == {s.name: s.default for s in TRAINING_SETTINGS + DYNAMIC_AGENTS_SETTINGS}


class NotASetting:
    def __repr__(self):
        return "NotASetting()"


@pytest.mark.parametrize("setting", TRAINING_SETTINGS + DYNAMIC_AGENTS_SETTINGS,
                         ids=lambda s: s.name)
def test_every_setting_is_checked_with_one_clear_error(setting):
    config = RoMAConfig().environment("finding_home", env_config=FH)
    setattr(config, setting.name, NotASetting())
    with pytest.raises(ValueError, match=rf"^{setting.name}=NotASetting\(\) is not allowed; "):
        config.validate()
    assert setting.error(setting.default) is None          # the default passes its check


@pytest.mark.parametrize("config_class", [RoMAConfig, MATD3AttentionConfig, MAACConfig])
def test_validate_only_checks(config_class):
    schedule = [{"at_episode": 3, "join": {"green": 1}},
                {"at_episode": 4, "join": {"red": 1}, "by": "env"}]
    config = (config_class().environment("finding_home", env_config={**FH, "capacity": 3})
              .callbacks(RLlibCallback).dynamic_agents(agent_schedule=schedule[:1]))
    def state():      # RLlib's own validate() resolves `simple_optimizer` (-1 → False)
        return {k: repr(v) for k, v in config.to_dict().items() if k != "simple_optimizer"}

    before = state()
    config.validate()
    assert state() == before
    assert not config.is_multi_agent         # the policies are set when RoMA is built


def test_environment_takes_over_the_schedule_entries_the_algorithm_applies():
    schedule = [{"at_episode": 3, "join": {"green": 1}},
                {"at_episode": 4, "join": {"red": 1}, "by": "env"}]
    config = RoMAConfig().environment("finding_home", env_config={**FH, "schedule": schedule})
    assert config.agent_schedule == schedule[:1]
    assert config.env_config == {**FH, "schedule": schedule[1:]}
    config.environment(env_config={"schedule": [schedule[1]]})     # a new env schedule
    assert config.agent_schedule is None                          # replaces the old one


def test_a_schedule_put_into_env_config_by_hand_is_refused():
    config = RoMAConfig().environment("finding_home", env_config=FH)
    config.env_config["schedule"] = [{"at_episode": 3, "join": {"green": 1}}]
    with pytest.raises(ValueError, match=r"env_config\['schedule'\] holds 1 entries that the "
                                         r"algorithm applies"):
        config.validate()


def test_the_roster_callback_stays_first():
    class Mine(RLlibCallback):
        pass

    config = RoMAConfig().callbacks(Mine)
    assert config.callbacks_class == [DynamicAgentsCallback, Mine]
    config.callbacks(callbacks_class=[Mine, DynamicAgentsCallback])
    assert config.callbacks_class == [DynamicAgentsCallback, Mine]
    config.callbacks_class = [Mine]                     # set by hand: refused, not reordered
    with pytest.raises(ValueError, match=r"DynamicAgentsCallback must come first"):
        config.environment("finding_home", env_config=FH).validate()


def test_an_unknown_training_setting_names_the_closest_allowed():
    with pytest.raises(ValueError, match=r"unknown training setting\(s\) \['hiden_dim'\]; "
                                         r"closest allowed: \{'hiden_dim': \['hidden_dim'"):
        RoMAConfig().training(hiden_dim=16)


def test_a_probe_env_is_built_once_per_env_config():
    config = RoMAConfig().environment("finding_home", env_config=FH)
    assert config.make_probe_env() is config.copy().make_probe_env()
    assert config.make_probe_env() is not config.make_probe_env({"capacity": 4})


def test_docs_settings_md_is_current():
    """Regenerate with: python -m rllib_roma.algorithms.settings_doc > docs/settings.md"""
    path = Path(__file__).resolve().parents[1] / "docs" / "settings.md"
    assert path.read_text() == settings_markdown()
