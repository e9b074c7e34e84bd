"""Bad control settings are rejected at scenario load, with the key path in the message."""

from __future__ import annotations

import pytest

from protocol.errors import ScenarioError
from protocol.scenario_load import load_scenario, with_overrides


@pytest.mark.parametrize(
    "overrides, path",
    [
        ({"control.horizon": 0}, "control.horizon"),
        ({"control.horizon": -3}, "control.horizon"),
        ({"control.u_min_mps2": [5.0, -4.0]}, "control.u_min_mps2[0]"),
        ({"control.du_min_mps2": [-1.0, 2.0]}, "control.du_min_mps2[1]"),
        ({"control.q": [1.0, -1.0, 1.0, 1.0]}, "control.q"),
        ({"control.qf": [[1.0, 2.0, 0, 0], [2.0, 1.0, 0, 0], [0, 0, 1.0, 0], [0, 0, 0, 1.0]]}, "control.qf"),
        ({"control.r": [1.0, -0.5]}, "control.r"),
        ({"control.min_speed_mps": 0.0}, "control.min_speed_mps"),
    ],
)
def test_bad_control_settings_rejected_with_key_path(overrides, path):
    with pytest.raises(ScenarioError) as info:
        with_overrides(load_scenario(), overrides)
    assert info.value.path == path
    assert str(info.value).startswith(path + ":")


def test_psd_but_singular_weights_are_accepted():
    sc = with_overrides(load_scenario(), {"control.q": [1.0, 1.0, 0.0, 0.0]})
    assert sc.control.q[2][2] == 0.0
