"""OpenAI-compatible backend specifics, against the local stand-in server."""

from __future__ import annotations

import socket

import pytest
from llm_standin import GOOD_DECISION, StandinServer

from policyllm.llm import (
    BackendResponseError,
    BackendUnavailable,
    ConstraintUnsupported,
    Decision,
    JsonSchemaConstraint,
    decision_constraint,
    decision_json_schema,
    generate_typed,
    load_grammar,
    make_backend,
)
from policyllm.llm.openai_backend import OpenAIBackend
from policyllm.spec import BackendSettings


def test_request_carries_model_schema_and_sampling():
    with StandinServer() as server:
        backend = OpenAIBackend(server.url, "tiny-model", seed=7)
        constraint = JsonSchemaConstraint(decision_json_schema(), name="Decision")
        typed = generate_typed(backend, "judge this", Decision, constraint, max_tokens=30,
                               temperature=0.2, stop=["\n\n"])
    body = server.requests[0]
    assert typed.value == Decision.model_validate_json(GOOD_DECISION)
    assert body["model"] == "tiny-model"
    assert body["messages"] == [{"role": "user", "content": "judge this"}]
    assert body["max_tokens"] == 30 and body["temperature"] == 0.2 and body["seed"] == 7
    assert body["stop"] == ["\n\n"] and body["stream"] is True
    fmt = body["response_format"]
    assert fmt["type"] == "json_schema"
    assert fmt["json_schema"]["name"] == "Decision"
    assert fmt["json_schema"]["schema"] == decision_json_schema()
    assert typed.result.extra["usage_reported"]


def test_decision_constraint_is_the_schema_for_http_backends():
    backend = OpenAIBackend("http://127.0.0.1:9/v1", "m")
    assert isinstance(decision_constraint(backend), JsonSchemaConstraint)


def test_non_streaming_server_and_missing_usage():
    with StandinServer(stream=False, usage=False) as server:
        result = OpenAIBackend(server.url, "m").generate("hi", max_tokens=8)
    assert result.text.startswith("The car")
    assert result.output_tokens == 0 and not result.extra["usage_reported"]


def test_api_key_comes_from_the_named_variable(monkeypatch):
    monkeypatch.setenv("POLICYLLM_TEST_KEY", "sk-test-123")
    with StandinServer() as server:
        OpenAIBackend(server.url, "m", api_key_env="POLICYLLM_TEST_KEY").generate("hi")
    assert server.headers[0]["Authorization"] == "Bearer sk-test-123"


def test_missing_api_key_variable_is_a_clear_error(monkeypatch):
    monkeypatch.delenv("POLICYLLM_TEST_KEY", raising=False)
    backend = OpenAIBackend("http://127.0.0.1:9/v1", "m", api_key_env="POLICYLLM_TEST_KEY")
    with pytest.raises(BackendUnavailable, match="POLICYLLM_TEST_KEY"):
        backend.generate("hi")


def test_http_error_and_unreachable_server():
    with StandinServer(status=500) as server:
        with pytest.raises(BackendResponseError, match="HTTP 500"):
            OpenAIBackend(server.url, "m").generate("hi")
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]  # nothing listens here once the socket closes
    with pytest.raises(BackendUnavailable):
        OpenAIBackend(f"http://127.0.0.1:{port}/v1", "m").generate("hi", timeout_s=2)


def test_lark_grammar_is_unsupported_over_http():
    with pytest.raises(ConstraintUnsupported, match="lark"):
        OpenAIBackend("http://127.0.0.1:9/v1", "m").generate(
            "hi", constraint=load_grammar("decision"))


def test_factory_builds_the_openai_backend():
    backend = make_backend(BackendSettings(kind="openai", model="served",
                                           base_url="http://127.0.0.1:8080/v1/"))
    assert isinstance(backend, OpenAIBackend)
    assert backend.base_url == "http://127.0.0.1:8080/v1" and backend.model_name == "served"
    with pytest.raises(BackendUnavailable, match="base_url"):
        make_backend(BackendSettings(kind="openai", model="served"))
