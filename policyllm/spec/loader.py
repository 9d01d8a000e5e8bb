"""Load profiles and parameter spaces from YAML with every problem listed, located and explained."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ValidationError

from ..behaviours import BehaviourSpec
from ..resources import BUILTIN_PREFIX, resolve_builtin
from .errors import Problem, SpecError
from .parameters import ParameterSpace, mpc_binding_problems, semantic_problems
from .profile import Profile
from .yamlio import LineMap, read_yaml

__all__ = [
    "load_profile",
    "load_parameter_space",
    "default_profile",
    "default_profile_path",
    "resolve_ref",
    "profile_from_dict",
    "builtin_parameter_space",
]

DEFAULT_PROFILE = "builtin:default"


def default_profile_path() -> Path:
    return resolve_builtin(DEFAULT_PROFILE)


def resolve_ref(ref: str | Path, base_dir: Path) -> Path:
    """Resolve a file reference: ``builtin:NAME``, absolute, or relative to ``base_dir``."""
    text = str(ref)
    if text.startswith(BUILTIN_PREFIX):
        return resolve_builtin(text)
    path = Path(text)
    try:
        path = path.expanduser()
        return path if path.is_absolute() else (base_dir / path).resolve()
    except (OSError, RuntimeError, ValueError):  # unknown ~user, NUL byte, name too long ...
        return path if path.is_absolute() else base_dir / path  # unusable; is_file() says so


def _is_file(path: Path) -> bool:
    """``path.is_file()`` that answers False for names the OS refuses (too long ...)."""
    try:
        return path.is_file()
    except (OSError, ValueError):
        return False


def _sentence(err: dict[str, Any]) -> str:
    kind = err.get("type", "")
    if kind == "extra_forbidden":
        return "unknown field (not part of the schema; check the spelling)"
    if kind == "missing":
        return "required field is missing"
    msg = str(err.get("msg", "invalid value"))
    value = err.get("input")
    if kind in {"float_parsing", "float_type", "int_parsing", "int_type", "bool_parsing",
                "string_type", "dict_type", "list_type", "literal_error", "model_type"}:
        return f"{msg} (got {value!r})"
    return msg


def _pydantic_problems(exc: ValidationError, prefix: str, lines: LineMap, file: str) -> list[Problem]:
    out: list[Problem] = []
    for err in exc.errors():
        parts = [str(p) for p in err["loc"]]
        # drop the union-branch tags pydantic inserts (e.g. 'Condition', 'AllOf')
        parts = [p for p in parts if not (p[:1].isupper() and p.isidentifier())] or parts
        location = ".".join([prefix, *parts] if prefix else parts)
        line = lines.get(location)
        while line is None and "." in location:
            location_parent = location.rsplit(".", 1)[0]
            line = lines.get(location_parent)
            if line is not None:
                break
            location = location_parent
        out.append(Problem(".".join([prefix, *parts] if prefix else parts), _sentence(err), line, file))
    return out


def _with_lines(problems: list[Problem], lines: LineMap, file: str) -> list[Problem]:
    out = []
    for p in problems:
        loc = p.location
        line = lines.get(loc)
        while line is None and "." in loc:
            loc = loc.rsplit(".", 1)[0]
            line = lines.get(loc)
        out.append(Problem(p.location, p.message, line, file))
    return out


def _validate(model: type[BaseModel], data: Any, prefix: str, lines: LineMap, file: str):
    try:
        return model.model_validate(data), []
    except ValidationError as exc:
        return None, _pydantic_problems(exc, prefix, lines, file)


def _space_from(raw: Any, where: str, lines: LineMap, file: str) -> tuple[ParameterSpace | None, list[Problem]]:
    space, problems = _validate(ParameterSpace, raw, where, lines, file)
    if space is not None:
        problems = _with_lines(semantic_problems(space, where), lines, file)
        return (space if not problems else None), problems
    # structural errors: still check the entries that did parse, so every problem is listed
    if isinstance(raw, dict) and isinstance(raw.get("parameters"), dict):
        from .parameters import ParameterSpec

        good = {}
        for name, entry in raw["parameters"].items():
            try:
                good[str(name)] = ParameterSpec.model_validate(entry)
            except ValidationError:
                continue
        if good:
            partial = ParameterSpace.model_construct(parameters=good, relations=[])
            extra = [
                p for p in semantic_problems(partial, where) if ".relations" not in p.location
            ]
            problems += _with_lines(extra, lines, file)
    return None, problems


@lru_cache(maxsize=1)
def builtin_parameter_space() -> ParameterSpace:
    """The built-in parameter space (``builtin:parameters``), loaded once (it is frozen)."""
    return load_parameter_space("builtin:parameters")


def load_parameter_space(path: str | Path) -> ParameterSpace:
    """Load a parameter-space YAML file (``parameters:`` + ``relations:``)."""
    file_path = resolve_ref(path, Path.cwd())
    data, lines = read_yaml(file_path)
    space, problems = _space_from(data, "", lines, str(file_path))
    if problems or space is None:
        raise SpecError(problems, file_path)
    return space


_BEHAVIOUR_FILE_KEYS = {"behaviours", "thresholds", "description"}


def _behaviour_file(ref: str, base_dir: Path, where: str, lines: LineMap, file: str
                    ) -> tuple[dict[str, Any], list[Problem]]:
    """Read a behaviour-library file (``behaviours:`` mapping, optional ``thresholds:``)."""
    path = resolve_ref(ref, base_dir)
    if not _is_file(path):
        return {}, [Problem(where, f"referenced file not found: {path}", lines.get(where), file)]
    try:
        data, file_lines = read_yaml(path)
    except SpecError as exc:
        return {}, list(exc.problems)
    name = str(path)
    if not isinstance(data, dict) or not isinstance(data.get("behaviours"), dict):
        return {}, [Problem("behaviours", "a behaviour file is a mapping with a 'behaviours:' "
                            "mapping of name -> behaviour", file_lines.get("behaviours", 1), name)]
    problems = [Problem(str(key), "unknown field (a behaviour file has behaviours, thresholds, "
                        "description)", file_lines.get(str(key)), name)
                for key in data if key not in _BEHAVIOUR_FILE_KEYS]
    thresholds = data.get("thresholds") or {}
    if not isinstance(thresholds, dict) or not all(
            isinstance(v, int | float) and not isinstance(v, bool) for v in thresholds.values()):
        problems.append(Problem("thresholds", "thresholds must map names to numbers",
                                file_lines.get("thresholds"), name))
    specs: dict[str, Any] = {}
    for key, entry in data["behaviours"].items():
        spec, sub = _validate(BehaviourSpec, entry, f"behaviours.{key}", file_lines, name)
        problems += sub
        if spec is not None:
            specs[str(key)] = spec
    return specs, problems


def _behaviours_from(raw: str | list, base_dir: Path, lines: LineMap, file: str
                     ) -> tuple[dict[str, Any], list[Problem]]:
    """``behaviours:`` given as a file reference, or a list of references and inline mappings.

    Later entries override earlier ones of the same name.
    """
    merged: dict[str, Any] = {}
    problems: list[Problem] = []
    for index, entry in enumerate([raw] if isinstance(raw, str) else raw):
        where = "behaviours" if isinstance(raw, str) else f"behaviours.{index}"
        if isinstance(entry, str):
            specs, sub = _behaviour_file(entry, base_dir, where, lines, file)
        elif isinstance(entry, dict):
            specs, sub = {}, []
            for key, value in entry.items():
                spec, more = _validate(BehaviourSpec, value, f"{where}.{key}", lines, file)
                sub += more
                if spec is not None:
                    specs[str(key)] = spec
        else:
            specs, sub = {}, [Problem(where, "expected a behaviour file reference or a mapping",
                                      lines.get(where), file)]
        merged.update(specs)
        problems += sub
    return merged, problems


def profile_from_dict(data: Any, base_dir: Path, source: Path | None = None,
                      lines: LineMap | None = None) -> Profile:
    """Validate a profile given as a mapping; relative paths resolve against ``base_dir``."""
    lines = lines or {}
    file = str(source) if source else "<profile>"
    if not isinstance(data, dict):
        raise SpecError([Problem("", "a profile must be a YAML mapping", 1, file)], source)
    data = dict(data)
    problems: list[Problem] = []

    space: ParameterSpace | None = None
    raw_space = data.get("parameters")
    if isinstance(raw_space, str):
        space_path = resolve_ref(raw_space, base_dir)
        if not _is_file(space_path):
            problems.append(Problem("parameters", f"referenced file not found: {space_path}",
                                    lines.get("parameters"), file))
        else:
            try:
                space_data, space_lines = read_yaml(space_path)
            except SpecError as exc:
                problems += exc.problems
            else:
                space, sub = _space_from(space_data, "", space_lines, str(space_path))
                problems += sub
                if space is not None:  # a profile's space drives the MPC: every slot bound
                    bound = _with_lines(mpc_binding_problems(space), space_lines,
                                        str(space_path))
                    problems += bound
                    space = None if bound else space
    elif raw_space is None:
        problems.append(Problem("parameters", "required field is missing", None, file))
    else:
        space, sub = _space_from(raw_space, "parameters", lines, file)
        problems += sub
        if space is not None:  # a profile's space drives the MPC: every slot bound
            bound = _with_lines(mpc_binding_problems(space, "parameters"), lines, file)
            problems += bound
            space = None if bound else space

    memories = data.get("memories")
    if isinstance(memories, dict):
        memories = dict(memories)
        for kind in ("hints", "mpc"):
            entries = memories.get(kind)
            if isinstance(entries, list):
                resolved = []
                for index, entry in enumerate(entries):
                    if not isinstance(entry, str):
                        resolved.append(entry)
                        continue
                    p = resolve_ref(entry, base_dir)
                    if not _is_file(p):
                        loc = f"memories.{kind}.{index}"
                        problems.append(Problem(loc, f"referenced file not found: {p}",
                                                lines.get(loc), file))
                    resolved.append(str(p))
                memories[kind] = resolved
        data["memories"] = memories

    raw_behaviours = data.get("behaviours")
    if isinstance(raw_behaviours, str | list):
        behaviours, sub = _behaviours_from(raw_behaviours, base_dir, lines, file)
        problems += sub
        data["behaviours"] = behaviours

    decision = data.get("decision")
    if isinstance(decision, dict) and isinstance(decision.get("cache_dir"), str):
        decision = dict(decision)
        decision["cache_dir"] = str(resolve_ref(decision["cache_dir"], base_dir))
        data["decision"] = decision

    backend = data.get("backend")
    for key in ("model", "adapter"):  # GGUF paths (model, LoRA adapter) resolve like others
        if isinstance(backend, dict) and isinstance(backend.get(key), str):
            value = backend[key]
            if value.endswith(".gguf") and not Path(value).is_absolute():
                backend = dict(backend)
                backend[key] = str(resolve_ref(value, base_dir))
                data["backend"] = backend

    rest = {k: v for k, v in data.items() if k != "parameters"}
    rest["parameters"] = space if space is not None else ParameterSpace.model_construct(
        parameters={}, relations=[])
    profile, sub = _validate(Profile, rest, "", lines, file)
    problems += [p for p in sub if not p.location.startswith("parameters")]
    if profile is not None and space is not None and not problems:
        for index, name in enumerate(profile.behaviours):
            if not name.replace("_", "").isalnum():
                problems.append(Problem(f"behaviours.{name}", "behaviour names must be words "
                                        f"(letters, digits, underscores), entry {index}",
                                        lines.get(f"behaviours.{name}"), file))
    if problems or profile is None or space is None:
        raise SpecError(problems or [Problem("", "invalid profile", None, file)], source)
    return profile.model_copy(update={"source": source})


def load_profile(path: str | Path | None = None) -> Profile:
    """Load a driving profile YAML (default: the built-in default profile)."""
    file_path = default_profile_path() if path is None else resolve_ref(path, Path.cwd())
    data, lines = read_yaml(file_path)
    return profile_from_dict(data, file_path.parent, file_path, lines)


def default_profile() -> Profile:
    """The built-in default profile."""
    return load_profile(None)
