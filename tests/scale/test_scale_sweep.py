"""Sweep specs, the product of their axes, and a small real sweep: the table of the serial
run equals the process pool's (1 and 2 workers) and local Ray's; a failing episode is
retried once and then reported."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from policyllm.cli import app
from policyllm.scale import (
    TIMING_COLUMNS,
    ControlWorker,
    SweepSpec,
    SweepSpecError,
    control_instruction_ids,
    load_sweep_spec,
    results_table,
    run_episodes,
    sweep_episodes,
)
from policyllm.scale.sweep import equal_tables

REPLY = Path(__file__).resolve().parents[2] / "examples" / "sweeps" / "scripted_reply.json"
EXAMPLE = REPLY.parent / "two_models.yaml"


def _spec_file(tmp_path: Path) -> Path:
    path = tmp_path / "small.yaml"
    path.write_text(
        "name: small\n"
        "models:\n"
        f"  - {{label: fixed, backend: scripted, model: {REPLY}}}\n"
        "tracks: [oval, no_such_track]\n"  # the second track's episodes fail every attempt
        "instructions: [E_C/0, E_R/1, E_V/3]\n"
        "form: numeric\ntop_k: 0\nseconds: 1.5\nmpc_solver: fatrop\n", encoding="utf-8")
    return path


def test_twenty_control_instructions():
    ids = control_instruction_ids()
    assert len(ids) == 20 and ids[0] == "E_C/0" and ids[-1] == "E_S/4"


def test_spec_product_is_numbered_in_axis_order():
    spec = SweepSpec(models=[{"label": "a"}, {"label": "b", "backend": "scripted",
                                              "model": "x.json"}],
                     tracks=["oval", "twisty"], instructions=["E_C/0", "E_S/4"], seeds=[0, 1])
    episodes = sweep_episodes(spec)
    assert [e.index for e in episodes] == list(range(16))
    assert (episodes[0].model.label, episodes[0].track, episodes[0].instruction,
            episodes[0].seed) == ("a", "oval", "E_C/0", 0)
    assert episodes[1].seed == 1 and episodes[2].instruction == "E_S/4"
    assert episodes[4].track == "twisty" and episodes[8].model.label == "b"


def test_example_spec_is_two_models_three_tracks_twenty_instructions():
    spec = load_sweep_spec(EXAMPLE)
    assert len(sweep_episodes(spec)) == 2 * 3 * 20
    assert [m.model for m in spec.models] == ["builtin", "gemma3-270m"]  # two real models
    assert spec.mpc_solver == "fatrop"  # rows independent of the machine's load


@pytest.mark.parametrize("text, problem", [
    ("instructions: [E_X/0]\n", "unknown control instruction"),
    ("colour: red\n", "colour"),
    ("models: []\n", "models"),
    ("models: [{label: a}, {label: a}]\n", "unique"),
    ("seconds: 0\n", "seconds"),
    ("- a list\n", "mapping"),
])
def test_bad_specs_are_refused_with_the_reason(tmp_path, text, problem):
    path = tmp_path / "bad.yaml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(SweepSpecError, match=problem):
        load_sweep_spec(path)
    result = CliRunner().invoke(app, ["sweep", str(path)])
    assert result.exit_code == 2


@pytest.mark.slow
def test_small_sweep_table_is_the_same_for_any_worker_count(tmp_path, ray_cluster):
    spec_path = _spec_file(tmp_path)
    out = tmp_path / "out"
    result = CliRunner().invoke(app, ["sweep", str(spec_path), "--out", str(out),
                                      "--json", str(tmp_path / "summary.json")])
    assert result.exit_code == 1, result.output  # the bad track's episodes failed
    for suffix in ("parquet", "csv", "json", "png"):
        assert (out / f"small.{suffix}").stat().st_size > 0
    import pyarrow.parquet as pq

    serial = pq.read_table(out / "small.parquet").to_pylist()
    assert [r["index"] for r in serial] == list(range(6))
    ok, failed = serial[:3], serial[3:]
    assert all(not r["failed"] and r["attempts"] == 1 for r in ok)
    assert [r["case"] for r in ok] == ["E_C", "E_R", "E_V"]
    assert all(r["committed"] and json.loads(r["committed"])["v_max"] == 1.5 for r in ok)
    assert all(isinstance(r["guard"], str) for r in ok)  # the guard's findings, joined
    assert all(r["failed"] and r["attempts"] == 2 and "no_such_track" in r["error"]
               for r in failed)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["episodes"] == 6 and summary["failed"] == 3

    episodes = sweep_episodes(load_sweep_spec(spec_path))
    for label, kwargs in (("one process", {"workers": 1}), ("two processes", {"workers": 2}),
                          ("local ray", {"workers": 2, "ray": "local"})):
        rows = results_table(run_episodes(episodes, ControlWorker, **kwargs))
        assert equal_tables(serial, rows, ignore=TIMING_COLUMNS), label
    assert not equal_tables(serial, serial[::-1], ignore=TIMING_COLUMNS)


@pytest.mark.slow
def test_small_real_model_sweep_is_the_same_on_two_ray_actors(ray_cluster):
    """The real built-in model, greedy: three episodes serially and on two local Ray actors
    (so each actor's backend has another history) give the same rows, raw output included."""
    spec = SweepSpec(models=[{"label": "smollm2", "model": "builtin", "timeout_s": 600}],
                     tracks=["oval"], instructions=["E_C/0", "E_V/3", "E_S/4"],
                     form="numeric", top_k=0, seconds=1.5, mpc_solver="fatrop")
    episodes = sweep_episodes(spec)
    serial = results_table(run_episodes(episodes, ControlWorker, workers=1))
    assert all(not r["failed"] and r["model_called"] and r["raw_output"] for r in serial)
    parallel = results_table(run_episodes(episodes, ControlWorker, workers=2, ray="local"))
    assert len({r["worker"] for r in parallel}) == 2  # both actors ran episodes
    assert equal_tables(serial, parallel, ignore=TIMING_COLUMNS)
