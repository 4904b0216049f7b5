"""The true plant of a scenario, resolved against the design (``docs/design.md`` §2.5).

A scenario's ``vehicle`` section is the design model (data file and uncertainty radius ``δ̄``); its
optional ``plant`` section is the true plant (data file and ``δ_CD``). :func:`plant_spec` is the one
place the plant is resolved: every construction of the plant (:func:`auv_drake.systems.plant.make_plant`)
and the ``plant`` block of ``metrics.json`` go through it. A plant outside the design's model set —
``|δ_CD| > δ̄`` or another data file — is flagged ``beyond_design`` with the reasons; the design is
not changed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from auv_drake.model.vehicle import VehicleParameters, load_vehicle

if TYPE_CHECKING:
    from auv_drake.scenario import Scenario

__all__ = ["PlantSpec", "plant_spec"]

_TOLERANCE = 1e-12


@dataclass(frozen=True)
class PlantSpec:
    """The resolved true plant and how it stands to the design.

    Attributes
    ----------
    data
        The plant's vehicle data file.
    delta_cd
        The plant's ``δ_CD`` (``h`` scaled by ``1 + δ_CD``).
    design_data
        The design model's data file (``vehicle.data``).
    design_uncertainty
        The design's ``δ̄``.
    reasons
        Why the plant is outside the design's model set ``{design model, |δ_CD| ≤ δ̄}``; empty inside it.
    """

    data: str
    delta_cd: float
    design_data: str
    design_uncertainty: float
    reasons: tuple[str, ...] = ()

    @property
    def beyond_design(self) -> bool:
        """Whether the model precondition of the certificate (plant inside the design's set) fails."""
        return bool(self.reasons)

    def vehicle(self) -> VehicleParameters:
        """The plant's coefficients."""
        return load_vehicle(self.data)

    def to_dict(self) -> dict[str, Any]:
        """The ``plant`` block of ``metrics.json``."""
        return {
            "data": self.data,
            "delta_cd": self.delta_cd,
            "design_data": self.design_data,
            "design_uncertainty": self.design_uncertainty,
            "beyond_design": self.beyond_design,
            "reasons": list(self.reasons),
        }


def plant_spec(scenario: Scenario) -> PlantSpec:
    """Resolve ``scenario``'s true plant: ``plant.data`` (default ``vehicle.data``) scaled by
    ``1 + plant.delta_cd`` (default ``vehicle.delta_cd``), against the design's ``vehicle.data`` and
    ``δ̄`` (:func:`auv_drake.scenario.design_uncertainty`)."""
    from auv_drake.scenario import design_uncertainty

    design_data = str(scenario.vehicle.data)
    data = design_data if scenario.plant.data is None else str(scenario.plant.data)
    delta = float(scenario.vehicle.delta_cd if scenario.plant.delta_cd is None else scenario.plant.delta_cd)
    radius = design_uncertainty(scenario)
    reasons = []
    if data != design_data:
        reasons.append(f"plant data {data!r} is not the design model {design_data!r}")
    if abs(delta) > radius + _TOLERANCE:
        reasons.append(f"plant delta_cd {delta:g} is outside the design uncertainty +-{radius:g}")
    return PlantSpec(data, delta, design_data, radius, tuple(reasons))
