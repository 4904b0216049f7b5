"""Shared fixtures."""

from __future__ import annotations

import pytest

from auv_drake.model.vehicle import VehicleParameters, load_vehicle
from auv_drake.scenario import Scenario, load_scenario


@pytest.fixture(scope="session")
def vehicle() -> VehicleParameters:
    return load_vehicle()


@pytest.fixture(scope="session")
def paper_scenario() -> Scenario:
    return load_scenario("paper")
