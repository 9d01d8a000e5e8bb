"""``policyllm sim`` and ``policyllm bench mpc``: options, validation, JSON contract."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from policyllm.cli import app
from policyllm.cli.sim import parse_parameter_args

runner = CliRunner()


def test_parse_parameter_args(tmp_path: Path) -> None:
    file = tmp_path / "p.yaml"
    file.write_text("qv: 4\nv_max: 2.5\n")
    values = parse_parameter_args([str(file), "qn=20,qalpha=3", "v_max=3"])
    assert values == {"qv": 4.0, "v_max": 3.0, "qn": 20.0, "qalpha": 3.0}
    with pytest.raises(ValueError, match="not a number"):
        parse_parameter_args(["qv=fast"])
    with pytest.raises(ValueError, match="neither key=value nor an existing file"):
        parse_parameter_args(["nothing.yaml"])


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["foo=1"], "unknown parameter"),
        (["qv=abc"], "not a number"),
        (["--track", "nowhere"], "no such built-in track"),
        (["--solver", "acados"], "unknown solver"),
        (["--strict", "v_min=3", "v_max=3.2"], "guard changed the parameters"),
    ],
)
def test_sim_rejects_bad_input_with_exit_2(args: list[str], message: str) -> None:
    result = runner.invoke(app, ["sim", *args])
    assert result.exit_code == 2, result.output
    assert message in " ".join(result.output.split())


def test_sim_json_and_plot(tmp_path: Path) -> None:
    out, png = tmp_path / "sim.json", tmp_path / "sim.png"
    result = runner.invoke(app, ["sim", "--track", "oval", "--seconds", "3", "--json", str(out),
                                 "--plot", str(png), "--params", "v_max=2"])
    assert result.exit_code == 0, result.output
    doc = json.loads(out.read_text())
    assert {"laps", "crashes", "metrics", "parameters", "solve", "realtime_factor"} <= set(doc)
    assert doc["parameters"]["v_max"] == 2.0
    assert doc["validation"]["status"] == "accepted"
    assert doc["crashes"] == 0 and doc["metrics"]["E_C"] > 0
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_bench_mpc_json(tmp_path: Path) -> None:
    out = tmp_path / "bench.json"
    result = runner.invoke(app, ["bench", "mpc", "--track", "oval", "--json", str(out)])
    assert result.exit_code == 0, result.output
    doc = json.loads(out.read_text())
    for key in ("p50_ms", "p99_ms", "max_ms", "solver", "n_steps",
                "sim_seconds_per_wall_second"):
        assert key in doc
    assert doc["laps"] == 1 and doc["n_steps"] > 100
    assert doc["p50_ms"] <= doc["p99_ms"] <= doc["max_ms"]


def test_sim_without_parameters_drives_the_profile_defaults(tmp_path: Path) -> None:
    out = tmp_path / "sim.json"
    result = runner.invoke(app, ["sim", "--track", "oval", "--seconds", "2", "--json", str(out)])
    assert result.exit_code == 0, result.output
    doc = json.loads(out.read_text())
    assert doc["validation"] == {"validated_by": "parameter space", "status": "defaults"}
    from policyllm.spec import default_profile

    assert doc["parameters"] == default_profile().parameters.defaults()
    assert {"points_clipped", "fit_residual_rms_m"} <= set(doc["track"])
