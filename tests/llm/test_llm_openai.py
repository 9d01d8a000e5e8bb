"""OpenAI-compatible backend: what it sends and how it negotiates the structured-output form.

Fast tests use the fake server (fixed replies); the slow ones the real llama-cpp-python server
on the built-in model (``conftest.llama_server``).
"""

from __future__ import annotations

import socket

import pytest
from fake_openai_server import GOOD_DECISION, FakeOpenAIServer

from policyllm.llm import (
    BackendResponseError,
    BackendUnavailable,
    ConstraintNotApplied,
    Decision,
    JsonSchemaConstraint,
    decision_constraint,
    decision_json_schema,
    generate_typed,
    load_grammar,
    make_backend,
)
from policyllm.llm.lark_gbnf import lark_parser
from policyllm.llm.openai_backend import OpenAIBackend
from policyllm.spec import BackendSettings

MESSAGES = [{"role": "system", "content": "You check whether a car does what was asked. "
                                          "Answer in JSON."},
            {"role": "user", "content": "Instruction: stay on the centerline\n"
                                        "d_pos [m]: 0.80 0.90 0.95\n"
                                        "Does the car follow the instruction?"}]


def test_request_carries_model_schema_and_sampling():
    with FakeOpenAIServer() as server:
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
    assert typed.result.extra["structured_form"] == "json_schema"
    assert backend.structured_form == "json_schema" and len(server.requests) == 1


def test_negotiation_falls_back_like_llama_cpp_python_needs():
    # llama-cpp-python's server answers json_schema with HTTP 500 and takes json_object+schema
    with FakeOpenAIServer(refuse=frozenset({"json_schema"})) as server:
        backend = OpenAIBackend(server.url, "m")
        typed = generate_typed(backend, "judge", Decision, decision_constraint(backend))
        again = generate_typed(backend, "judge", Decision, decision_constraint(backend))
    assert [r["response_format"]["type"] for r in server.requests] == \
        ["json_schema", "json_object", "json_object"]
    assert server.requests[1]["response_format"]["schema"] == decision_json_schema()
    assert typed.value.action == again.value.action == "change"
    assert backend.structured_form == "json_object"


def test_negotiation_reaches_the_grammar_field_and_fails_loudly_when_nothing_applies():
    with FakeOpenAIServer(refuse=frozenset({"json_schema"}),
                          ignore=frozenset({"json_object"})) as server:
        backend = OpenAIBackend(server.url, "m")
        generate_typed(backend, "judge", Decision, decision_constraint(backend))
    assert server.requests[-1]["grammar"].startswith("root ::= ")
    assert backend.structured_form == "grammar"
    with FakeOpenAIServer(refuse=frozenset({"json_schema", "grammar"}),
                          ignore=frozenset({"json_object"})) as server:
        backend = OpenAIBackend(server.url, "m")
        with pytest.raises(ConstraintNotApplied) as info:
            generate_typed(backend, "judge", Decision, decision_constraint(backend))
    message = str(info.value)
    assert "json_schema: HTTP 500" in message and "json_object: output is not JSON" in message
    assert backend.structured_form is None  # the next call negotiates again


def test_a_fixed_form_is_not_negotiated():
    with FakeOpenAIServer(refuse=frozenset({"json_schema"})) as server:
        backend = make_backend(BackendSettings(kind="openai", model="m", base_url=server.url,
                                               structured_output="grammar"))
        generate_typed(backend, "judge", Decision, decision_constraint(backend))
    assert len(server.requests) == 1 and "grammar" in server.requests[0]


def test_lark_grammar_goes_as_the_grammar_field():
    with FakeOpenAIServer() as server:
        OpenAIBackend(server.url, "m").generate("hi", constraint=load_grammar("decision"))
    assert "t-char" in server.requests[0]["grammar"]
    assert "response_format" not in server.requests[0]


def test_non_streaming_server_and_missing_usage():
    with FakeOpenAIServer(usage=False) as server:
        result = OpenAIBackend(server.url, "m", stream=False).generate("hi", max_tokens=8)
    assert result.text.startswith("The car")
    assert result.output_tokens == 0 and not result.extra["usage_reported"]


def test_api_key_comes_from_the_named_variable(monkeypatch):
    monkeypatch.setenv("POLICYLLM_TEST_KEY", "sk-test-123")
    with FakeOpenAIServer() as server:
        OpenAIBackend(server.url, "m", api_key_env="POLICYLLM_TEST_KEY").generate("hi")
    assert server.headers[0]["authorization"] == "Bearer sk-test-123"


def test_missing_api_key_variable_is_a_clear_error(monkeypatch):
    monkeypatch.delenv("POLICYLLM_TEST_KEY", raising=False)
    backend = OpenAIBackend("http://127.0.0.1:9/v1", "m", api_key_env="POLICYLLM_TEST_KEY")
    with pytest.raises(BackendUnavailable, match="POLICYLLM_TEST_KEY"):
        backend.generate("hi")


def test_http_error_and_unreachable_server():
    with FakeOpenAIServer(status=503) as server:
        with pytest.raises(BackendResponseError, match="HTTP 503"):
            OpenAIBackend(server.url, "m").generate("hi")
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]  # nothing listens here once the socket closes
    with pytest.raises(BackendUnavailable):
        OpenAIBackend(f"http://127.0.0.1:{port}/v1", "m").generate("hi", timeout_s=2)


def test_factory_builds_the_openai_backend():
    backend = make_backend(BackendSettings(kind="openai", model="served",
                                           base_url="http://127.0.0.1:8080/v1/"))
    assert isinstance(backend, OpenAIBackend)
    assert backend.base_url == "http://127.0.0.1:8080/v1" and backend.model_name == "served"
    assert isinstance(decision_constraint(backend), JsonSchemaConstraint)
    with pytest.raises(BackendUnavailable, match="base_url"):
        make_backend(BackendSettings(kind="openai", model="served"))


@pytest.mark.slow
def test_real_llama_cpp_python_server_negotiates_and_decides(llama_server):
    """The user's case: llm-mode decisions against llama-cpp-python's own server."""
    backend = make_backend(BackendSettings(kind="openai", model="builtin", base_url=llama_server,
                                           timeout_s=120))
    typed = generate_typed(backend, MESSAGES, Decision, decision_constraint(backend))
    assert backend.structured_form == "json_object"  # json_schema got HTTP 500
    assert typed.value.adhering == (typed.value.action == "continue")
    later = generate_typed(backend, MESSAGES, Decision, decision_constraint(backend))
    assert later.result.extra["structured_form"] == "json_object"


@pytest.mark.slow
def test_real_server_takes_our_gbnf_and_lark_accepts_the_answer(llama_server):
    backend = OpenAIBackend(llama_server, "builtin", timeout_s=120, structured_output="grammar")
    grammar = load_grammar("decision")
    result = backend.generate(MESSAGES, constraint=grammar, max_tokens=80)
    lark_parser(grammar.lark).parse(result.text)
    assert Decision.model_validate_json(result.text)
    unstreamed = OpenAIBackend(llama_server, "builtin", timeout_s=120, stream=False,
                               structured_output="grammar")
    reply = unstreamed.generate(MESSAGES, constraint=grammar, max_tokens=80)
    assert reply.text == result.text  # greedy: streaming changes nothing
    assert reply.extra["usage_reported"] and reply.prompt_tokens > 0
