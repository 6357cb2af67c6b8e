"""Design-file keys of the controllers for saturation, delay and preview: delay, anti_windup, preview."""

from __future__ import annotations

from pathlib import Path

import pytest

import flexctrl
from flexctrl.design import DesignError, load_design
from flexctrl.models.linearize import coupled_model
from flexctrl.report import build_controller

TWO_LINK = Path(flexctrl.__file__).parent / "designs" / "two_link.toml"


def _problems(overrides):
    with pytest.raises(DesignError) as err:
        load_design(TWO_LINK, overrides=overrides)
    return {p.path: p.message for p in err.value.problems}


def test_defaults_and_values_reach_the_controllers():
    d = load_design(TWO_LINK)
    by = {c.name: c for c in d.controllers}
    assert all(c.delay == 0 for c in d.controllers)
    assert by["LQI"].options["anti_windup"] is True and by["MPC"].options["preview"] is True
    assert "anti_windup" not in by["PD"].options and "preview" not in by["LQI"].options
    assert d.data["controllers"][2]["delay"] == 0  # the resolved design records what was run
    d = load_design(TWO_LINK, overrides=["controllers[2].delay=1", "controllers[2].anti_windup=false",
                                         "controllers[4].preview=false"])
    by = {c.name: c for c in d.controllers}
    assert by["LQI"].delay == 1 and "delay" not in by["LQI"].options
    dm = coupled_model(d.arm, d.configuration, n_modes=d.design_modes, lumping=d.lumping)
    assert build_controller(by["LQI"], dm, 2, d.torque_limit).info["anti_windup"] is False
    assert build_controller(by["MPC"], dm, 2, d.torque_limit).preview_steps == 0
    assert build_controller(load_design(TWO_LINK).controllers[4], dm, 2, d.torque_limit).preview_steps == 50


@pytest.mark.parametrize("override, path, words", [
    ("controllers[2].delay=-1", "controllers[2].delay", ">= 0"),
    ("controllers[2].delay=1.5", "controllers[2].delay", "integer"),
    ("controllers[0].anti_windup=false", "controllers[0].anti_windup", "'lqi' only"),
    ("controllers[2].preview=true", "controllers[2].preview", "'mpc' only"),
    ("controllers[2].anti_windup=1", "controllers[2].anti_windup", "true or false"),
])
def test_bad_controller_keys_name_their_path(override, path, words):
    problems = _problems([override])
    assert path in problems and words in problems[path], problems
