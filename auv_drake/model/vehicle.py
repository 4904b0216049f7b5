"""Vehicle data: the one place hydrodynamic coefficients come from.

The coefficients live in the package data file ``auv_drake/data/remus100.yaml`` (REMUS 100,
Prestero 2001; see the header of that file for the modelling choices). :func:`load_vehicle`
reads it into the frozen dataclass :class:`VehicleParameters`; every model, synthesis and
controller module takes a ``VehicleParameters`` instead of numbers of its own.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
import yaml

__all__ = ["VehicleParameters", "load_vehicle", "available_vehicles"]


@dataclass(frozen=True)
class VehicleParameters:
    """Rigid-body, added-mass, drag, lift and fin coefficients of a torpedo AUV (SI units).

    Names follow Prestero (2001): e.g. ``Y_uv`` multiplies ``u v`` in the sway force, ``Y_uudr``
    multiplies ``u² δ_r``. The frame origin is the centre of buoyancy; ``z_g`` is the height of the
    centre of gravity below it (``x_g = y_g = 0``).
    """

    name: str
    rho: float
    mass: float
    weight: float
    buoyancy: float
    length: float
    diameter: float
    Ixx: float
    Iyy: float
    Izz: float
    z_g: float
    # added mass
    X_udot: float
    Y_vdot: float
    Y_rdot: float
    Z_wdot: float
    Z_qdot: float
    M_wdot: float
    M_qdot: float
    N_vdot: float
    N_rdot: float
    # added-mass cross terms
    X_wq: float
    X_qq: float
    X_vr: float
    X_rr: float
    # quadratic drag
    X_uu: float
    Y_vv: float
    Y_rr: float
    Z_ww: float
    Z_qq: float
    M_ww: float
    M_qq: float
    N_vv: float
    N_rr: float
    # body and fin lift, Munk moment
    Y_uv: float
    Y_ur: float
    Z_uw: float
    Z_uq: float
    M_uw: float
    M_uq: float
    N_uv: float
    N_ur: float
    # fin control derivatives
    Y_uudr: float
    N_uudr: float
    Z_uuds: float
    M_uuds: float
    fin_physical_limit_rad: float

    def mass_matrix(self) -> np.ndarray:
        """Return the 5x5 inertia matrix ``M`` (``docs/design.md`` §2.3) for ``ν = (u, v, w, q, r)``."""
        m, zg = self.mass, self.z_g
        return np.array(
            [
                [m - self.X_udot, 0.0, 0.0, m * zg, 0.0],
                [0.0, m - self.Y_vdot, 0.0, 0.0, -self.Y_rdot],
                [0.0, 0.0, m - self.Z_wdot, -self.Z_qdot, 0.0],
                [m * zg, 0.0, -self.M_wdot, self.Iyy - self.M_qdot, 0.0],
                [0.0, -self.N_vdot, 0.0, 0.0, self.Izz - self.N_rdot],
            ]
        )

    def replace(self, **changes: float) -> VehicleParameters:
        """Return a copy with some coefficients changed (e.g. for sensitivity studies)."""
        return dataclasses.replace(self, **changes)


def available_vehicles() -> list[str]:
    """Names of the vehicle data files shipped with the package."""
    folder = resources.files("auv_drake") / "data"
    return sorted(p.name.removesuffix(".yaml") for p in folder.iterdir() if p.name.endswith(".yaml"))


def load_vehicle(name_or_path: str | Path = "remus100") -> VehicleParameters:
    """Load vehicle data from a package data file (by name) or a YAML path.

    Parameters
    ----------
    name_or_path
        ``"remus100"`` (the default) or the path of a YAML file with the layout of
        ``auv_drake/data/remus100.yaml``.

    Returns
    -------
    VehicleParameters
        The frozen coefficient set.
    """
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml") and path.exists():
        text = path.read_text()
    else:
        resource = resources.files("auv_drake") / "data" / f"{name_or_path}.yaml"
        if not resource.is_file():
            raise ValueError(
                f"vehicle: unknown vehicle data {str(name_or_path)!r} "
                f"(available: {', '.join(available_vehicles())}, or a .yaml path)"
            )
        text = resource.read_text()
    raw = yaml.safe_load(text)
    flat: dict[str, float | str] = {
        "name": str(raw["vehicle"]),
        "rho": raw["rho"],
        "mass": raw["mass"],
        "weight": raw["weight"],
        "buoyancy": raw["buoyancy"],
        "length": raw["length"],
        "diameter": raw["diameter"],
        "Ixx": raw["inertia"]["Ixx"],
        "Iyy": raw["inertia"]["Iyy"],
        "Izz": raw["inertia"]["Izz"],
        "z_g": raw["r_g"][2],
        "fin_physical_limit_rad": np.deg2rad(raw["fins"]["physical_limit_deg"]),
    }
    if raw["r_g"][0] != 0.0 or raw["r_g"][1] != 0.0:
        raise ValueError("vehicle.r_g: the 5-DOF model assumes x_g = y_g = 0")
    for group in ("added_mass", "added_mass_cross", "quadratic_drag", "lift", "fins"):
        for key, value in raw[group].items():
            if key != "physical_limit_deg":
                flat[key] = value
    fields = {f.name for f in dataclasses.fields(VehicleParameters)}
    missing = fields - flat.keys()
    if missing:
        raise ValueError(f"vehicle: data file lacks {sorted(missing)}")
    return VehicleParameters(**{k: (v if k == "name" else float(v)) for k, v in flat.items() if k in fields})
