"""The scripted backend and the factory."""

from __future__ import annotations

import json

import pytest

from policyllm.llm import BackendResponseError, BackendUnavailable, ScriptedBackend, make_backend
from policyllm.spec import BackendSettings


def test_replays_in_order_and_records_calls():
    backend = ScriptedBackend(["one", lambda prompt, constraint: f"echo {prompt}"])
    assert backend.generate("a").text == "one"
    assert backend.generate("b").text == "echo b"
    assert [c.prompt for c in backend.calls] == ["a", "b"]
    with pytest.raises(BackendResponseError, match="no output left"):
        backend.generate("c")


def test_cycle_repeats():
    backend = ScriptedBackend(["x"], cycle=True)
    assert [backend.generate("p").text for _ in range(3)] == ["x", "x", "x"]


def test_factory_scripted_from_outputs_and_file(tmp_path):
    backend = make_backend(BackendSettings(kind="scripted"), outputs=["hi"])
    assert backend.generate("p").text == "hi"
    script = tmp_path / "outputs.json"
    script.write_text(json.dumps(["first", {"adhering": True}]))
    from_file = make_backend(BackendSettings(kind="scripted", model=str(script)))
    assert from_file.generate("p").text == "first"
    assert json.loads(from_file.generate("p").text) == {"adhering": True}


def test_factory_scripted_errors(tmp_path):
    with pytest.raises(BackendUnavailable, match="outputs"):
        make_backend(BackendSettings(kind="scripted"))
    with pytest.raises(BackendUnavailable, match="not found"):
        make_backend(BackendSettings(kind="scripted", model=str(tmp_path / "none.json")))
    bad = tmp_path / "bad.json"
    bad.write_text('{"not": "a list"}')
    with pytest.raises(BackendUnavailable, match="list"):
        make_backend(BackendSettings(kind="scripted", model=str(bad)))


def test_missing_gguf_is_backend_unavailable(tmp_path):
    with pytest.raises(BackendUnavailable, match="not found"):
        make_backend(BackendSettings(kind="llamacpp", model=str(tmp_path / "none.gguf")))
