"""The ``paper-certified`` scenario: the disturbance scaled so the tube's guarantee applies.

Scaling ``τ_d`` by the certified fraction of the paper synthesis is not enough by itself: the
mismatch bound also holds the ``δ_CD h(x̄)`` part, which does not scale with ``τ_d``, so the
re-synthesis at that scale still certifies less than 1 in heading. :func:`certify_disturbance`
therefore bisects the disturbance scale for the largest value whose synthesis certifies the *whole*
computed bound (``certified_fraction = 1``) in every channel. It is identical to the scenario
itself when that already certifies at full scale. Every synthesis it makes is cached.
"""

from __future__ import annotations

import dataclasses
import warnings

from auv_drake.scenario import Scenario
from auv_drake.synthesis.results import TubeSynthesis
from auv_drake.synthesis.synthesize import synthesize

__all__ = ["certify_disturbance", "resolve_synthesis"]


def _at_scale(scenario: Scenario, scale: float) -> Scenario:
    disturbance = dataclasses.replace(scenario.disturbance, scale=scale, scale_to_certified=False)
    return scenario.replace(disturbance=disturbance)


def _synthesize_quietly(scenario: Scenario) -> TubeSynthesis:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return synthesize(scenario)


def certify_disturbance(scenario: Scenario, tolerance: float = 0.005) -> tuple[Scenario, TubeSynthesis]:
    """Largest disturbance scale ``s ≤ scenario.disturbance.scale`` certified in every channel.

    Returns
    -------
    scenario
        A copy with ``disturbance.scale = s`` (and ``scale_to_certified`` cleared).
    synthesis
        The synthesis at that scale (``certified_fraction == 1`` in every channel).
    """
    full = scenario.disturbance.scale
    result = _synthesize_quietly(_at_scale(scenario, full))
    if result.certified_fraction >= 1.0:
        return _at_scale(scenario, full), result
    low, high = 0.0, full
    best = _synthesize_quietly(_at_scale(scenario, 0.0))
    if best.certified_fraction < 1.0:
        raise ValueError(
            "disturbance.scale_to_certified: even without the disturbance the synthesis certifies only "
            f"{best.certified_fraction:.3f} of the mismatch bound (δ_CD part); no certified scale exists"
        )
    while high - low > tolerance * max(full, 1e-12):
        middle = 0.5 * (low + high)
        candidate = _synthesize_quietly(_at_scale(scenario, middle))
        if candidate.certified_fraction >= 1.0:
            low, best = middle, candidate
        else:
            high = middle
    return _at_scale(scenario, low), best


def resolve_synthesis(scenario: Scenario) -> tuple[Scenario, TubeSynthesis]:
    """The scenario as run and its offline synthesis: the one resolver of
    ``disturbance.scale_to_certified`` (``compare``, ``simulate``, ``falsify``, ``bench``).

    With ``scale_to_certified`` the certified disturbance scale is resolved
    (:func:`certify_disturbance`); otherwise the scenario is returned as it is with its synthesis.
    """
    if scenario.disturbance.scale_to_certified:
        return certify_disturbance(scenario)
    return scenario, synthesize(scenario)
