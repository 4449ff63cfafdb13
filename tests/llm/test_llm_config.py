from __future__ import annotations

import json

import pytest

from popddl.diagnostics import PopddlError
from popddl.llm.config import LLMConfig, load_config

SECRET = "sk-config-secret-0042"


def test_defaults_are_the_papers_setting():
    config = load_config(environ={})
    assert config.temperature == 0.0
    assert config.text_model == config.vision_model == "gpt-5.4"
    assert config.key_value() is None


def test_environment_and_precedence(tmp_path):
    path = tmp_path / "llm.toml"
    path.write_text('[llm]\nbase_url = "http://file/v1"\ntext_model = "file-model"\nmax_concurrency = 3\n')
    env = {"POPDDL_LLM_BASE_URL": "http://env/v1", "OPENAI_BASE_URL": "http://ignored/v1",
           "OPENAI_API_KEY": SECRET, "POPDDL_LLM_REPLAY_ONLY": "false",
           "POPDDL_LLM_CONFIG": str(path)}
    config = load_config(environ=env, text_model="arg-model", vision_model=None)
    assert config.base_url == "http://env/v1"  # environment beats file
    assert config.text_model == "arg-model"  # arguments beat both
    assert config.vision_model == "gpt-5.4"  # None arguments are ignored
    assert config.max_concurrency == 3  # from the file
    assert config.replay_only is False
    assert config.key_value() == SECRET
    env["POPDDL_LLM_API_KEY"] = "sk-popddl-first"
    assert load_config(environ=env).key_value() == "sk-popddl-first"


def test_json_file_and_api_key_env(tmp_path, monkeypatch):
    path = tmp_path / "llm.json"
    path.write_text(json.dumps({"base_url": "http://localhost:11434/v1", "api_key_env": "MY_LLM_KEY",
                                "text_model": "qwen3:8b", "vision_model": "qwen2.5vl:7b"}))
    monkeypatch.setenv("MY_LLM_KEY", SECRET)
    config = load_config(path, environ={})
    assert config.vision_model == "qwen2.5vl:7b"
    assert config.key_value() == SECRET


def test_key_is_masked_everywhere():
    config = LLMConfig(api_key=SECRET)
    for text in (repr(config), str(config), f"{config}", json.dumps(config.redacted()),
                 config.model_dump_json()):
        assert SECRET not in text
    assert config.key_value() == SECRET


def test_bad_toml_is_located(tmp_path):
    path = tmp_path / "llm.toml"
    path.write_text('[llm]\nbase_url = "http://x/v1"\ntimeout_sec = = 3\n')
    with pytest.raises(PopddlError) as exc:
        load_config(path, environ={})
    d = exc.value.diagnostics[0]
    assert (d.code, d.file, d.line) == ("M002", str(path), 3)
    assert d.column is not None


def test_bad_json_is_located(tmp_path):
    path = tmp_path / "llm.json"
    path.write_text('{\n  "base_url": "x",\n  "timeout_sec": ,\n}')
    with pytest.raises(PopddlError) as exc:
        load_config(path, environ={})
    d = exc.value.diagnostics[0]
    assert (d.code, d.line, d.column) == ("M002", 3, 18)


def test_unknown_setting_is_located(tmp_path):
    path = tmp_path / "llm.toml"
    path.write_text(f'api_key = "{SECRET}"\n\nmax_concurency = 8\n')
    with pytest.raises(PopddlError) as exc:
        load_config(path, environ={})
    d = exc.value.diagnostics[0]
    assert (d.code, d.line, d.column) == ("M001", 3, 1)
    assert "max_concurency" in d.found
    assert SECRET not in str(exc.value)


def test_bad_environment_value_names_the_variable():
    with pytest.raises(PopddlError) as exc:
        load_config(environ={"POPDDL_LLM_MAX_CONCURRENCY": "0"})
    d = exc.value.diagnostics[0]
    assert d.code == "M001" and "POPDDL_LLM_MAX_CONCURRENCY" in d.message and d.found == "'0'"


def test_missing_file_and_non_table(tmp_path):
    with pytest.raises(PopddlError, match="M002"):
        load_config(tmp_path / "absent.toml", environ={})
    path = tmp_path / "list.json"
    path.write_text("[1]")
    with pytest.raises(PopddlError, match="table of settings"):
        load_config(path, environ={})


def test_endpoint_configured(tmp_path):
    from popddl.llm.config import endpoint_configured

    assert not endpoint_configured({})
    assert endpoint_configured({"OPENAI_API_KEY": SECRET})  # the hosted endpoint
    assert endpoint_configured({"POPDDL_LLM_BASE_URL": "http://localhost:8000/v1"})
    path = tmp_path / "llm.toml"
    path.write_text('base_url = "http://localhost:11434/v1"\n')
    assert endpoint_configured({"POPDDL_LLM_CONFIG": str(path)})
    path.write_text("base_url = = 1\n")
    assert endpoint_configured({"POPDDL_LLM_CONFIG": str(path)})  # used, it reports M002


def test_temperature_can_be_left_out():
    assert load_config(environ={"POPDDL_LLM_TEMPERATURE": "null"}).temperature is None
    assert load_config(environ={"POPDDL_LLM_TEMPERATURE": "0.7"}).temperature == 0.7


def test_temperature_none_in_toml(tmp_path):
    path = tmp_path / "llm.toml"
    path.write_text('temperature = "none"\n')
    assert load_config(path, environ={}).temperature is None
