"""Where the LLM/VLM endpoint is and how to talk to it.

Values come, in increasing priority, from the defaults below, a TOML or JSON file (the
``[llm]`` table of a TOML file, or its top level), the environment, and keyword arguments.
The API key is held as a :class:`pydantic.SecretStr`, so ``repr``/``str`` of a config (and of
anything that prints it) show ``**********``, never the key.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, SecretStr, ValidationError

from popddl.diagnostics import PopddlError
from popddl.llm.errors import line_col, llm_error

Role = Literal["text", "vision"]
# How an answer schema is sent, in the order the client tries them (see client.FORMS):
# OpenAI's json_schema; json_object with the schema beside it (llama.cpp, llama-cpp-python);
# json_object with the schema in the prompt; plain text with the schema in the prompt.
ResponseFormat = Literal["json_schema", "json_object_schema", "json_object", "text"]

# environment variable -> config field; the first one set wins for fields named twice
ENV_VARS: tuple[tuple[str, str], ...] = (
    ("POPDDL_LLM_BASE_URL", "base_url"),
    ("OPENAI_BASE_URL", "base_url"),
    ("POPDDL_LLM_API_KEY", "api_key"),
    ("OPENAI_API_KEY", "api_key"),
    ("POPDDL_LLM_TEXT_MODEL", "text_model"),
    ("POPDDL_LLM_VISION_MODEL", "vision_model"),
    ("POPDDL_LLM_TEMPERATURE", "temperature"),
    ("POPDDL_LLM_TIMEOUT", "timeout_sec"),
    ("POPDDL_LLM_MAX_TOKENS", "max_tokens"),
    ("POPDDL_LLM_MAX_RETRIES", "max_retries"),
    ("POPDDL_LLM_MAX_CONCURRENCY", "max_concurrency"),
    ("POPDDL_LLM_REPAIR_ATTEMPTS", "repair_attempts"),
    ("POPDDL_LLM_RESPONSE_FORMAT", "response_format"),
    ("POPDDL_LLM_CACHE_DIR", "cache_dir"),
    ("POPDDL_LLM_REPLAY_ONLY", "replay_only"),
)
CONFIG_ENV = "POPDDL_LLM_CONFIG"

# The paper ran every stage on GPT-5.4 at temperature 0.
PAPER_MODEL = "gpt-5.4"


class LLMConfig(BaseModel):
    """Endpoint, models per role, and the request policy (retries, repair, concurrency)."""

    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True)

    base_url: str | None = None
    api_key: SecretStr | None = None
    # The name of an environment variable holding the key, so a config file need not.
    api_key_env: str | None = None
    text_model: str = PAPER_MODEL
    vision_model: str = PAPER_MODEL
    # None: send no temperature (for models that accept only their default)
    temperature: float | None = Field(0.0, ge=0.0, le=2.0)
    max_tokens: int | None = Field(None, gt=0)
    seed: int | None = None
    timeout_sec: float = Field(120.0, gt=0)
    max_retries: int = Field(4, ge=0, le=20)
    backoff_base_sec: float = Field(1.0, ge=0)
    backoff_max_sec: float = Field(30.0, ge=0)
    # Relative jitter on each backoff delay, drawn from the client's Generator (0: none).
    backoff_jitter: float = Field(0.25, ge=0, le=1)
    max_concurrency: int = Field(4, ge=1, le=256)
    repair_attempts: int = Field(2, ge=0, le=10)
    response_format: ResponseFormat = "json_schema"
    image_detail: Literal["auto", "low", "high"] = "auto"
    cache_dir: Path | None = None
    replay_only: bool = False

    def model_for(self, role: Role) -> str:
        return self.vision_model if role == "vision" else self.text_model

    def key_value(self) -> str | None:
        """The API key itself (for the HTTP client only; never print it)."""
        if self.api_key is not None:
            return self.api_key.get_secret_value()
        if self.api_key_env:
            return os.environ.get(self.api_key_env) or None
        return None

    def redacted(self) -> dict[str, Any]:
        """A JSON-serializable view for reports, with the key reduced to set/unset."""
        data = self.model_dump(mode="json", exclude={"api_key"})
        data["api_key"] = "set" if self.key_value() else "unset"
        return data


def load_config(
    path: str | os.PathLike | None = None,
    *,
    environ: Mapping[str, str] | None = None,
    **overrides: Any,
) -> LLMConfig:
    """Build a config from a file (``path`` or ``$POPDDL_LLM_CONFIG``), the environment and
    keyword overrides (``None`` overrides are ignored, so CLI options can pass through)."""
    env = os.environ if environ is None else environ
    values: dict[str, Any] = {}
    origin: dict[str, str] = {}
    file_text: str | None = None
    file_name: str | None = None
    if path is None and env.get(CONFIG_ENV):
        path = env[CONFIG_ENV]
    if path is not None:
        file_name = str(path)
        file_values, file_text = _read_file(Path(path))
        values.update(file_values)
        origin.update({k: "file" for k in file_values})
    seen: set[str] = set()
    for var, field in ENV_VARS:
        if field in seen or not env.get(var):
            continue
        seen.add(field)
        values[field] = env[var]
        origin[field] = f"environment variable {var}"
    for field, value in overrides.items():
        if value is not None:
            values[field] = value
            origin[field] = "argument"
    if values.get("replay_only") in ("0", "false", "no", ""):
        values["replay_only"] = False
    if isinstance(values.get("temperature"), str) and values["temperature"].lower() in (
        "null", "none"
    ):
        values["temperature"] = None  # send no temperature
    try:
        return LLMConfig.model_validate(values)
    except ValidationError as exc:
        first = exc.errors()[0]
        field = str(first["loc"][0]) if first["loc"] else "?"
        where: dict[str, Any] = {}
        source = origin.get(field, "configuration")
        if source == "file" and file_text is not None:
            where = {"file": file_name, **_locate_key(file_text, field)}
        found = "the key's value" if field == "api_key" else repr(values.get(field))
        if first["type"] == "extra_forbidden":
            found = f"unknown setting {field!r}"
        raise llm_error(
            "M001",
            f"invalid LLM setting {field!r} ({source}): {first['msg']}",
            expected=_expected(field),
            found=found,
            **where,
        ) from None


def endpoint_configured(environ: Mapping[str, str] | None = None) -> bool:
    """Whether the settings name an endpoint to use: a base URL (a local or other server),
    or an API key for the hosted one, from the environment or ``$POPDDL_LLM_CONFIG``.
    A broken config file counts as configured, so using it reports the error."""
    env = os.environ if environ is None else environ
    try:
        config = load_config(environ=env)
    except PopddlError:
        return True
    return config.base_url is not None or config.key_value() is not None


def _expected(field: str) -> str:
    info = LLMConfig.model_fields.get(field)
    if info is None:
        return "one of " + ", ".join(sorted(LLMConfig.model_fields))
    kind = info.annotation
    text = kind.__name__ if isinstance(kind, type) else str(kind)
    return f"{field} as {text.replace('typing.', '').replace('pydantic.types.', '')}"


def _read_file(path: Path) -> tuple[dict[str, Any], str]:
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise llm_error(
            "M002", f"cannot read LLM config file: {exc.strerror}", file=str(path)
        ) from None
    except UnicodeDecodeError:
        raise llm_error("M002", "LLM config file is not UTF-8 text", file=str(path)) from None
    if path.suffix.lower() == ".json":
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise llm_error(
                "M002", f"LLM config file is not valid JSON: {exc.msg}",
                file=str(path), line=exc.lineno, column=exc.colno,
            ) from None
    else:
        try:
            import tomllib
        except ModuleNotFoundError:  # Python 3.10
            raise llm_error(
                "M002", "TOML config files need Python 3.11 or later", file=str(path),
                expected="a .json config file on this Python",
            ) from None
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            match = re.search(r"\(at line (\d+), column (\d+)\)", str(exc))
            where = {"line": int(match[1]), "column": int(match[2])} if match else {}
            msg = re.sub(r"\s*\(at line.*\)$", "", str(exc))
            raise llm_error(
                "M002", f"LLM config file is not valid TOML: {msg}", file=str(path), **where
            ) from None
    if isinstance(data, dict) and isinstance(data.get("llm"), dict):
        data = data["llm"]
    if not isinstance(data, dict):
        raise llm_error(
            "M002", "LLM config file must hold a table of settings", file=str(path),
            expected="a TOML table or JSON object", found=type(data).__name__,
        )
    return data, text


def _locate_key(text: str, key: str) -> dict[str, int]:
    match = re.search(rf'(?m)^\s*"?{re.escape(key)}"?\s*[=:]', text)
    if match is None:
        return {}
    line, column = line_col(text, match.start() + len(match[0]) - len(match[0].lstrip()))
    return {"line": line, "column": column}
