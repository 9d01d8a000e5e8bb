"""The built-in default profile and its parameter space."""

from __future__ import annotations

from policyllm.spec import default_profile, parse_relation

PAPER_TUNABLES = {
    "qv", "qn", "qalpha", "qac", "qddelta", "alat_max",
    "a_min", "a_max", "v_min", "v_max", "track_safety_margin",
}


def test_default_profile_declares_the_eleven_tunables() -> None:
    space = default_profile().parameters
    assert set(space.names) == PAPER_TUNABLES
    for spec in space.parameters.values():
        assert spec.unit
        assert spec.min < spec.max
        assert spec.min <= spec.default <= spec.max


def test_defaults_satisfy_every_relation_and_reverse_is_reachable() -> None:
    space = default_profile().parameters
    assert space.contains(space.defaults())
    assert space.parameters["v_min"].min < 0
    assert space.parameters["v_max"].min < 0
    # a reversing set is inside the space
    reverse = {**space.defaults(), "v_min": -1.5, "v_max": -0.8}
    assert space.contains(reverse)


def test_levels_lie_inside_their_ranges() -> None:
    space = default_profile().parameters
    for spec in space.parameters.values():
        for value in (spec.levels or {}).values():
            assert spec.min <= value <= spec.max


def test_relation_parser_handles_linear_forms() -> None:
    (rel,) = parse_relation("v_min + 0.5 <= v_max")
    assert rel.coeffs == {"v_min": 1.0, "v_max": -1.0}
    assert rel.bound == -0.5
    (ge,) = parse_relation("2 * a_max >= -a_min / 2")
    assert ge.holds({"a_max": 1.0, "a_min": -4.0})
    assert not ge.holds({"a_max": 0.9, "a_min": -4.0})
    assert len(parse_relation("qv == qn")) == 2
