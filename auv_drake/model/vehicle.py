"""Vehicle data: the one place hydrodynamic coefficients come from.

The coefficients live in package data files: ``auv_drake/data/remus100.yaml`` (REMUS 100,
Prestero 2001; see the header of that file for the modelling choices) and
``auv_drake/data/remus100_mss.yaml`` (the REMUS 100 of Fossen's MSS Python Vehicle Simulator, an
independent plant with optional terms Prestero's form lacks; ``docs/design.md`` §2.1). :func:`load_vehicle`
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
    # optional terms (``docs/design.md`` §2.1), zero unless the data file has them
    # linear damping, force = coeff * exp(-fade * U_r) * velocity, U_r = |(u_r, v_r, w_r)|
    X_u: float = 0.0
    Y_v: float = 0.0
    Z_w: float = 0.0
    M_q: float = 0.0
    N_r: float = 0.0
    X_u_fade: float = 0.0
    Y_v_fade: float = 0.0
    Z_w_fade: float = 0.0
    M_q_fade: float = 0.0
    N_r_fade: float = 0.0
    # strip-theory cross-flow drag on sway and yaw: Y = -c sum |v + x r|(v + x r) dx, N = -c sum x |.|(.) dx
    crossflow_coefficient: float = 0.0
    crossflow_stations: tuple[float, ...] = ()
    crossflow_strip_width: float = 0.0
    # vertical-plane wing lift and drag on the hull (angle of attack alpha = atan2(w_r, u_r))
    liftdrag_area: float = 0.0
    liftdrag_span: float = 0.0
    liftdrag_cd0: float = 0.0
    liftdrag_oswald: float = 0.0
    liftdrag_rho: float = 0.0
    # fin drag, X = coeff * u^2 * delta^2
    X_uudrdr: float = 0.0
    X_uudsds: float = 0.0

    @property
    def extended_hydrodynamics(self) -> bool:
        """Whether any optional hydrodynamic term (linear damping, cross-flow strips, hull lift/drag) is set.

        The channel models and the estimator of the controllers carry only the Prestero-form terms, so a
        vehicle with extended hydrodynamics can be a plant but not a design model (``docs/design.md`` §2.1).
        """
        return any((self.X_u, self.Y_v, self.Z_w, self.M_q, self.N_r, self.crossflow_coefficient,
                    self.liftdrag_area))

    @property
    def fin_drag(self) -> bool:
        """Whether the fins have a drag term ``X_uudrdr`` or ``X_uudsds``."""
        return bool(self.X_uudrdr or self.X_uudsds)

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
    _read_optional_terms(raw, flat)
    fields = {f.name for f in dataclasses.fields(VehicleParameters)}
    optional = {f.name for f in dataclasses.fields(VehicleParameters) if f.default is not dataclasses.MISSING}
    missing = fields - optional - flat.keys()
    if missing:
        raise ValueError(f"vehicle: data file lacks {sorted(missing)}")
    return VehicleParameters(**{k: (v if k in ("name", "crossflow_stations") else float(v))
                                for k, v in flat.items() if k in fields})


_LINEAR_DAMPING = ("X_u", "Y_v", "Z_w", "M_q", "N_r")


def _number(value: object, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
        raise ValueError(f"vehicle.{name}: expected a finite number, got {value!r}")
    return float(value)


def _read_optional_terms(raw: dict, flat: dict) -> None:
    """The optional groups ``linear_damping``, ``crossflow_drag``, ``hull_lift_drag`` and ``fin_drag``
    (all absent from ``remus100.yaml``: Prestero's model has none of them)."""
    for group in ("crossflow_drag", "hull_lift_drag"):
        needed = {"crossflow_drag": ("rho", "draft", "cd_2d", "length", "strips"),
                  "hull_lift_drag": ("area", "span", "cd0", "oswald_efficiency", "rho")}[group]
        if raw.get(group) and not all(k in raw[group] for k in needed):
            raise ValueError(f"vehicle.{group}: needs {', '.join(needed)}")
    damping = raw.get("linear_damping") or {}
    fade = damping.get("fade_s_m", {}) or {}
    for key in _LINEAR_DAMPING:
        if key in damping:
            flat[key] = _number(damping[key], f"linear_damping.{key}")
        if key in fade:
            flat[f"{key}_fade"] = _number(fade[key], f"linear_damping.fade_s_m.{key}")
    unknown = set(damping) - set(_LINEAR_DAMPING) - {"fade_s_m"}
    if unknown:
        raise ValueError(f"vehicle.linear_damping: unknown terms {sorted(unknown)} "
                         f"(known: {', '.join(_LINEAR_DAMPING)})")
    crossflow = raw.get("crossflow_drag")
    if crossflow:
        rho, draft, cd = (_number(crossflow[k], f"crossflow_drag.{k}") for k in ("rho", "draft", "cd_2d"))
        length = _number(crossflow["length"], "crossflow_drag.length")
        strips = int(crossflow["strips"])
        if strips < 1:
            raise ValueError(f"vehicle.crossflow_drag.strips: must be at least 1, got {strips}")
        width = length / strips
        count = strips + 1  # stations at both ends and in between, each weighted by one strip width
        flat["crossflow_coefficient"] = 0.5 * rho * draft * cd
        flat["crossflow_stations"] = tuple(float(-length / 2 + i * width) for i in range(count))
        flat["crossflow_strip_width"] = width
    lift = raw.get("hull_lift_drag")
    if lift:
        for key, name in (("area", "liftdrag_area"), ("span", "liftdrag_span"), ("cd0", "liftdrag_cd0"),
                          ("oswald_efficiency", "liftdrag_oswald"), ("rho", "liftdrag_rho")):
            flat[name] = _number(lift[key], f"hull_lift_drag.{key}")
    fin_drag = raw.get("fin_drag") or {}
    for key in ("X_uudrdr", "X_uudsds"):
        if key in fin_drag:
            flat[key] = _number(fin_drag[key], f"fin_drag.{key}")
