"""Scenario files, parsed once into one `Scenario` (robots, topology, fault plan, run settings)
that every engine and process takes its part of.  Imports agent/ and topology/ only."""

from sim.scenario.load import is_scenario_data, load_scenario, load_scenario_dict, parse_scenario
from sim.scenario.model import Initial, RobotSpec, Scenario, SpeedProfile
from sim.scenario.paths import PATH_KINDS, path_to_dict

__all__ = ["Initial", "PATH_KINDS", "RobotSpec", "Scenario", "SpeedProfile", "is_scenario_data", "load_scenario",
           "load_scenario_dict", "parse_scenario", "path_to_dict"]
