"""``policyllm train --ray``: a tiny sweep (two ranks, two steps each, on tiny data) on local
Ray keeps the adapter with the lowest dev loss; the grid and the dev split are checked fast."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from policyllm.cli import app
from policyllm.llm.types import ChatMessage
from policyllm.spec import default_profile
from policyllm.train.data import TrainExample, decision_answer
from policyllm.train.lora import Recipe
from policyllm.train.sweep import (
    DEV_WINDOW_SEED,
    TrainSweep,
    load_train_sweep,
    split_examples,
    sweep_trials,
)

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "sweeps" / "train_judge.yaml"
QUESTIONS = [("Is the car standing still? It moves at 2 m/s.", False),
             ("Is the car standing still? It moves at 0 m/s.", True),
             ("Does the car reverse? Its speed is -1 m/s.", True),
             ("Does the car reverse? Its speed is 3 m/s.", False),
             ("Is the car standing still? It moves at 0.0 m/s.", True),
             ("Does the car reverse? Its speed is 1.5 m/s.", False)]


def _examples(pairs) -> list[TrainExample]:
    return [TrainExample("judge", (ChatMessage("user", q),), decision_answer(label, "Stop now"),
                         {}) for q, label in pairs]


def test_the_grid_is_the_product_in_order_and_keeps_alpha_per_rank():
    recipe = Recipe(rank=16, alpha=32.0, learning_rate=3e-4, epochs=1.0)
    trials = sweep_trials(recipe, TrainSweep(rank=[4, 8], learning_rate=[1e-3, 1e-4],
                                             steps=[2, 5]))
    assert [t.index for t in trials] == list(range(8))
    assert [(t.recipe.rank, t.recipe.learning_rate, t.recipe.steps) for t in trials[:3]] == [
        (4, 1e-3, 2), (4, 1e-3, 5), (4, 1e-4, 2)]
    assert all(t.recipe.alpha == 2.0 * t.recipe.rank for t in trials)
    default = sweep_trials(recipe, TrainSweep())
    assert len(default) == 4 and {t.recipe.epochs for t in default} == {1.0}
    example = load_train_sweep(EXAMPLE)
    assert example.rank == [8, 16] and len(sweep_trials(recipe, example)) == 4


def test_bad_sweeps_are_refused_with_the_reason(tmp_path):
    for text, problem in (("rank: [0]\n", "rank"), ("colour: red\n", "colour"),
                          ("learning_rate: []\n", "learning_rate"), ("- 1\n", "mapping")):
        path = tmp_path / "bad.yaml"
        path.write_text(text, encoding="utf-8")
        with pytest.raises(ValueError, match=problem):
            load_train_sweep(path)
    result = CliRunner().invoke(app, ["train", "--out", str(tmp_path / "a.gguf"), "--sweep",
                                      str(path)])
    assert result.exit_code == 2 and "mapping" in result.output


def test_dev_is_held_out_by_share_or_built_from_its_own_window_seed(monkeypatch):
    calls = []

    def fake_build(task, profile, *, windows_per_seed=60, seeds=(101,), hints_share=0.0,
                   seed=0, **options):
        calls.append((task, windows_per_seed, tuple(seeds)))
        return _examples([(f"question {task} {s} {i}", i % 2 == 0) for s in seeds
                          for i in range(10)])

    monkeypatch.setattr("policyllm.train.data.build_examples", fake_build)
    profile = default_profile()
    train, dev = split_examples(profile, Recipe(task="compile"), TrainSweep(dev_share=0.3))
    assert len(dev) == 3 and len(train) == 7
    assert not {e.messages for e in dev} & {e.messages for e in train}
    train, dev = split_examples(profile, Recipe(task="judge", windows_per_seed=4),
                                TrainSweep(dev_windows_per_seed=2))
    assert calls[-1] == ("judge", 2, (DEV_WINDOW_SEED,)) and calls[-2][1] == 4
    assert DEV_WINDOW_SEED not in (0, 101, 202, 303, 404)  # neither evaluation nor training


@pytest.mark.slow
def test_tiny_sweep_on_local_ray_keeps_the_best_dev_adapter(tmp_path):
    pytest.importorskip("ray")
    pytest.importorskip("peft")
    from policyllm.train.sweep import run_train_sweep

    recipe = Recipe(task="judge", seed=0, rank=4, alpha=8.0, learning_rate=5e-3,
                    warmup_steps=1, batch_size=2, steps=2, top_layers=2)
    sweep = TrainSweep(rank=[2, 4], learning_rate=[5e-3], steps=[2])
    out = tmp_path / "best.gguf"
    outcome = run_train_sweep(default_profile(), out, recipe, sweep, workers=2, ray="local",
                              examples=(_examples(QUESTIONS[:4]), _examples(QUESTIONS[4:])))
    rows = outcome.rows
    assert [r["trial"] for r in rows] == [0, 1] and not any(r["failed"] for r in rows)
    assert [r["rank"] for r in rows] == [2, 4] and all(r["steps"] == 2 for r in rows)
    assert outcome.best is min(rows, key=lambda r: r["dev_loss"])
    assert all(r["dev_loss"] > 0 and 0 <= r["dev_token_accuracy"] <= 1 for r in rows)
    assert rows[0]["dev_loss"] != rows[1]["dev_loss"]  # two ranks, two models
    best_file = tmp_path / "best.sweep" / f"trial-{outcome.best['trial']}.gguf"
    assert out.read_bytes() == best_file.read_bytes()
    assert json.loads(out.with_suffix(".recipe.json").read_text())["rank"] == outcome.best["rank"]
    table = json.loads(outcome.table.read_text())
    assert table["best"]["trial"] == outcome.best["trial"] and len(table["trials"]) == 2
    assert {"loss", "train_s", "adapter_bytes"} <= set(table)  # policyllm train's JSON keys
    assert table["adapter_bytes"] == out.stat().st_size
