"""``policyllm quantize``: llama.cpp's quantizer through llama-cpp-python, with speed figures."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from .common import JsonOpt, console, fail, write_json


def quantize_command(
    source: Annotated[Path, typer.Argument(help="input GGUF (f16 or quantized)")],
    target: Annotated[Path, typer.Argument(help="output GGUF")],
    quant_type: Annotated[str, typer.Option("--type", help="Q5_K_M | Q4_K_M | Q8_0 | Q4_0 | ...")
                          ] = "Q5_K_M",
    threads: Annotated[int | None, typer.Option("--threads", min=1)] = None,
    speed: Annotated[bool, typer.Option("--speed/--no-speed",
                                        help="measure tokens/s of input and output")] = True,
    json_out: JsonOpt = None,
) -> None:
    """Quantize a GGUF; reports the sizes and the prompt/decode tokens/s before and after."""
    from ..train.quantize import measure_speed, quantize_gguf

    try:
        data = quantize_gguf(source, target, quant_type, threads)
    except (ValueError, FileNotFoundError, RuntimeError) as exc:
        raise fail(str(exc)) from None
    console.print(f"{source.name} ({data['bytes_in'] / 1e6:.1f} MB) -> {target.name} "
                  f"({data['bytes_out'] / 1e6:.1f} MB, {data['type']}) in "
                  f"{data['quantize_s']:.1f} s", highlight=False)
    if speed:
        for key, path in (("speed_in", source), ("speed_out", target)):
            report = measure_speed(path, threads)
            data[key] = report.to_json()
            console.print(f"{path.name}: prompt {report.prompt_tokens_per_s:.0f} tok/s "
                          f"({report.prompt_tokens} tokens), decode "
                          f"{report.decode_tokens_per_s:.0f} tok/s", highlight=False)
        data["tokens_per_s"] = data["speed_out"]["tokens_per_s"]
    write_json(json_out, data)


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    app.command("quantize")(quantize_command)
