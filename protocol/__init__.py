"""The contract both ends share: scenario schema, frames and units, link physics, MAVLink dialect.

``protocol`` imports no other package of this project.
"""

from protocol.errors import ProtocolError, ScenarioError
from protocol.frames import GeodeticOrigin
from protocol.scenario import Scenario
from protocol.scenario_load import dump_scenario, load_scenario, parse_scenario, scenario_to_dict

__all__ = [
    "GeodeticOrigin",
    "ProtocolError",
    "Scenario",
    "ScenarioError",
    "dump_scenario",
    "load_scenario",
    "parse_scenario",
    "scenario_to_dict",
]
