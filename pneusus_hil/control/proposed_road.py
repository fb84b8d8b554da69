"""``proposed_road``: the proposed controller made ready for real roads.

It is the paper's law (:mod:`pneusus_hil.control.proposed`) with every departure the default
variant already has, plus what the road suite showed it needs (full state, 500 Hz, Wk RMS of
the body acceleration against passive; measured on this plant):

1. **The re-planning funnel** (:mod:`pneusus_hil.control.funnel`), as every funnel controller
   has by default. With the paper's funnel the proposed controller diverged on ISO 8608 class C
   at 20 m/s (2.9 s) and on the 5 cm x 2 m bump at 10 m/s (2.1 s).
2. **A road-following reference** x_d(t) (:mod:`pneusus_hil.control.reference`): a
   critically damped (damping 1.0) low-pass of the measured wheel height. With x_d = 0 and
   the re-planning funnel the proposed controller no longer diverged but was worse than
   passive on every ISO road of class B to D (+8 to +47 %); a 1 Hz road-following reference
   alone brought class B at 20 m/s to -4..+1 % and class C to +9..+11 %.
3. **Gains that fit the valve**: k1 = 3, k2 = 15, k3 = 3 (paper 35, 25, 10). The valve's
   authority is a force *rate* (about 9.8 kN/s at 10 V); the paper's gains ask the bellow to
   cancel the suspension forces up to wheel hop. k1 = 3 (instead of 35) took class B at 20 m/s
   from -4 % to -32 % and class C from +11 % to -20 %; k3 = 3 (instead of 10) stopped the
   controller from being worse than passive after short sharp bumps it cannot follow (the
   5 cm x 2 m bump at 10 m/s: +5.7 % with k3 = 10, -0.9 % with k3 = 3).
4. **A funnel that fits the road**: rho_inf = 1 cm (paper 2.9 mm), so e1 stays in the
   transform's near-linear part instead of re-planning near the edge: on the paper scenario the
   valve's total variation fell from 3,015 V to 175 V, on the 8 cm x 10 m bump at 5 m/s the
   Wk change from -10 % to -17 % with 27 -> 0 re-plans.
5. **A cut-off scheduled on the valve's demand** (0.5 Hz when the valve is idle, rising to
   1.2 Hz when it has been saturated half of the last ~3 s). A fixed cut-off cannot serve
   both: perfect tracking of a 1 Hz reference alone leaves only -55 % on the 5 cm x 5 m bump at
   10 m/s (the body follows the bump), while a 0.5 Hz reference makes the valve saturate on
   rough roads (class C at 20 m/s: -11 % with 0.5 Hz, -20 % with 1 Hz; the bump: -75 % with
   0.5 Hz, -51 % with 1 Hz). Scheduled: -75.5 % on the bump and -18 to -19 % on class C.

Tried and left out (each made the suite worse): a first-order low-pass on the virtual x5
command (2-10 Hz: limit cycles or class C only -5 %), a rate limit on it matched to the valve
(the sharp bumps +12 to +20 % worse than passive), a partial feed-forward of the nominal
spring/damper force, a rattle-space guard that blocks venting near the bump stops (bump
-75 % -> -44 % and still RSD > 1 on the sharp bump), a floor on x5 (trades one bump for
another), N(zeta) scaled to 1/g3 (zeta(0) = 1.75: worse on every rough road).

The ``[controller.proposed_road]`` table (:class:`~pneusus_hil.control.parameters.
ProposedRoadSettings`) sets k1, k2, k3, rho_inf_m and its own ``reference``; the shared
``[controller.reference]`` and ``[controller.performance] rho_inf_m`` do not apply to it.
"""

from __future__ import annotations

import dataclasses

from pneusus_hil.control.parameters import ControllerParameters
from pneusus_hil.control.proposed import ProposedController, ProposedVariant

ROAD_VARIANT = ProposedVariant(name="proposed_road")


def road_ready_parameters(parameters: ControllerParameters) -> ControllerParameters:
    """``parameters`` with the gains, funnel width and reference of ``proposed_road``."""
    road = parameters.proposed_road
    performance = dataclasses.replace(parameters.performance, rho_inf_m=road.rho_inf_m)
    return dataclasses.replace(
        parameters,
        k1=road.k1,
        k2=road.k2,
        k3=road.k3,
        performance=performance,
        reference=road.reference,
    )


def make_proposed_road(parameters: ControllerParameters, period_s: float) -> ProposedController:
    """The ``proposed_road`` controller stepping every ``period_s`` seconds."""
    return ProposedController(road_ready_parameters(parameters), period_s, ROAD_VARIANT)
