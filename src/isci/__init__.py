from .scenario import load_scenario, default_scenario, Scenario
