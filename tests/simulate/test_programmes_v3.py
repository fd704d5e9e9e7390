"""The v3 presets' programmes: interp sessions repeat a training session's structure, compose sessions combine what
training never combines, and finger-v3 ties the lateral bend's side to the bend regime."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from softprop_data.simulate import SimulationConfig, SimulationError
from softprop_data.simulate.presets import PRESETS
from softprop_data.simulate.programmes import (
    FINGER_V3_LATERAL_SIDE,
    ZONES,
    Programme,
    Role,
    draw_programme,
)
from softprop_data.simulate.simulator import Simulation

V3 = ("toy-v3", "balloon-v3", "finger-v3")
STRUCTURE = {
    "toy": ("active",),
    "balloon": ("contacts",),
    "finger": ("contact_zone", "bend_regime", "lateral_side"),
}


def _programmes(name: str) -> list[Programme]:
    programmes = Simulation(PRESETS[name].config(0.002)).programmes
    assert programmes is not None
    return programmes


def _structure(programme: Programme) -> dict[str, object]:
    params = dict(programme.params)
    if programme.body == "balloon":  # the contacts' kinds and quadrants; where exactly each presses is drawn anew
        params["contacts"] = [(contact["kind"], contact["zone"]) for contact in params["contacts"]]
    return {key: params[key] for key in STRUCTURE[programme.body]}


@pytest.mark.parametrize("name", V3)
def test_each_interp_session_repeats_the_structure_of_a_training_session_it_names_with_a_programme_of_its_own(
    name: str,
) -> None:
    programmes = _programmes(name)
    by_id = {f"s{index + 1:02d}": programme for index, programme in enumerate(programmes)}
    interp = [programme for programme in programmes if programme.role == "interp"]
    assert len(interp) == 2 and len({programme.repeats for programme in interp}) == 2  # without replacement
    for programme in interp:
        template = by_id[str(programme.repeats)]
        assert template.role == "train"
        assert _structure(programme) == _structure(template)
        assert programme.channels.keys() == template.channels.keys()
        ours, theirs = programme.at(3.0), template.at(3.0)
        assert any(not np.array_equal(ours[key], theirs[key]) for key in ours)  # its own seeds
        assert programme.to_metadata()["repeats"] == programme.repeats


def _drawn(body: str, seed: int, roles: tuple[Role, ...], rules: int = 2) -> list[Programme]:
    return [draw_programme(body, seed, index, role, 10.0, rules=rules) for index, role in enumerate(roles)]  # type: ignore[arg-type]


def test_the_toy_and_balloon_compose_sessions_follow_the_v2_held_out_rules() -> None:
    roles = PRESETS["toy-v3"].roles
    for programme in _drawn("toy", 32, tuple(role for role in roles if role != "interp")):
        assert (len(programme.params["active"]) >= 5) == (programme.role == "compose")
    for programme in _drawn("balloon", 31, tuple(role for role in PRESETS["balloon-v3"].roles if role != "interp")):
        quadrants = {ZONES.index(contact["zone"]) for contact in programme.params["contacts"]}
        opposite = any((quadrant + 2) % 4 in quadrants for quadrant in quadrants)
        assert opposite == (programme.role == "compose")


def test_finger_v3_training_bends_each_regime_to_its_own_side_and_compose_sessions_to_the_other() -> None:
    roles = tuple(role for role in PRESETS["finger-v3"].roles if role != "interp")
    programmes = _drawn("finger", 33, roles, rules=3)
    trained = set()
    for programme in programmes:
        regime, side = programme.params["bend_regime"], programme.params["lateral_side"]
        expected = FINGER_V3_LATERAL_SIDE[regime] * (-1 if programme.role == "compose" else 1)
        assert side == expected
        lateral = np.array([programme.at(time)["lateral"][0] for time in np.arange(0.0, 10.0, 0.1)])
        assert np.all(lateral * side >= 0.0) and np.abs(lateral).max() > 0.2  # on its side, and it moves
        if programme.role == "train":
            trained.add((programme.params["contact_zone"], regime))
    assert {regime for _, regime in trained} == {"mild", "strong"}  # each side is within training's range
    compose = [programme for programme in programmes if programme.role == "compose"]
    assert {programme.params["bend_regime"] for programme in compose} == {"mild", "strong"}


def test_programme_rules_three_changes_only_the_finger_and_only_the_v3_finger_preset_sets_it() -> None:
    for body, seed in (("toy", 32), ("balloon", 31)):
        for role in ("train", "val", "compose"):
            old, new = (draw_programme(body, seed, 1, role, 10.0, rules=rules) for rules in (2, 3))
            assert old.params == new.params and np.array_equal(
                old.at(2.0)["held" if body == "toy" else "press"], new.at(2.0)["held" if body == "toy" else "press"]
            )
    assert PRESETS["finger-v3"].config(0.01).programme_rules == 3
    for name in ("toy-v3", "balloon-v3", "finger-v2"):
        config = PRESETS[name].config(0.01)
        assert config.programme_rules == 2 and "programme_rules" not in config.to_dict()  # published bytes kept
    with pytest.raises(SimulationError, match="generation-2"):
        SimulationConfig("finger", frames=4, sessions=2, programme_rules=3).check()
    with pytest.raises(SimulationError, match="programme_rules must be 2 or 3"):
        dataclasses.replace(PRESETS["finger-v3"].config(0.01), programme_rules=4).check()  # type: ignore[arg-type]


def test_a_redraw_changes_the_interp_sessions_only_and_the_first_draw_keeps_its_published_streams() -> None:
    config = dataclasses.replace(PRESETS["balloon-v3"].config(0.002), interp_draw=0)
    first = Simulation(config).programmes
    again = Simulation(dataclasses.replace(config, interp_draw=5)).programmes
    assert first is not None and again is not None
    for old, new in zip(first, again, strict=True):
        same = old.params == new.params and np.array_equal(old.at(1.0)["press"], new.at(1.0)["press"])
        assert same == (old.role != "interp")
    assert "interp_draw" not in config.to_dict() and "interp_draw" not in PRESETS["balloon-v3"].to_dict()
    with pytest.raises(SimulationError, match="interp_draw must be 0"):
        dataclasses.replace(config, interp_draw=-1).check()
