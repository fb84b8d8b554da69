"""``proposed_road``: the proposed controller made ready for real roads.

It is the paper's law (:mod:`pneusus_hil.control.proposed`) with every departure the default
variant already has, plus what the road suite showed it needs. Measured on this plant, full
state, 500 Hz, Wk-weighted RMS body acceleration against passive (B, C: ISO 8608 class at
20 m/s, seeds 1-3; "bump": 5 cm x 5 m cosine bump at 10 m/s; "sharp": 2 cm x 2 m at 20 m/s;
the numbers are those of the tuning; the README's suite table is the current measurement):

1. **The re-planning funnel** (:mod:`pneusus_hil.control.funnel`), as every funnel controller
   has by default. With the paper's funnel the proposed controller diverges on class C (2.9 s)
   and on the 5 cm x 2 m bump at 10 m/s (2.1 s).
2. **A road-following reference** x_d(t) (:mod:`pneusus_hil.control.reference`). With x_d = 0
   (and the re-planning funnel) the proposed controller is worse than passive on the rough
   roads: B +19..+41 %, C +24..+27 %; with a 1 Hz road-following reference and the paper's
   gains: B -3..+3 %, C +8..+11 %.
3. **Gains that fit the valve**: k1 = 3, k2 = 15, k3 = 3 (paper 35, 25, 10). The valve's
   authority is a force *rate* (about 9.8 kN/s at 10 V) and the paper's gains ask the bellow to
   cancel the suspension forces up to wheel hop (saturated 64-84 % of the time). With the
   paper's gains and everything else of proposed_road: B -0..-9 %, C +6..+12 %; with these:
   B -30 %, C -18..-19 %. k3 = 3 rather than 10 keeps the controller from fighting short sharp
   bumps it cannot follow (the 5 cm x 2 m bump at 10 m/s: +7.2 % with k3 = 10, -0.9 % with 3).
4. **A funnel that fits the road**: rho_inf = 1 cm (paper 2.9 mm), so e1 stays where the
   transform is nearly linear: on the paper scenario the valve's total variation falls from
   792 V to 175 V; the bump -73 % -> -75.5 %, C -17..-18 % -> -18..-19 %.
5. **A cut-off scheduled on the valve's demand**: damping 1.0, 0.5 Hz while the valve is idle,
   rising to 1.2 Hz when it has been saturated half of the last ~3 s. A fixed cut-off cannot
   serve both: perfect tracking of a 1 Hz reference alone leaves only -55 % on the bump (the
   body follows it), and in closed loop a fixed 1 Hz gives the bump -54 % (C -20 %); a fixed
   0.5 Hz makes the valve saturate on rough roads (C -13..-14 %, bump -75.5 %). Scheduled:
   bump -75.5 %, C -18..-19 %, B -30 %. The price: on the sharpest short bumps (0.1 s at
   20 m/s) the low cut-off makes it fight a little (sharp +2.2 %, with a fixed 1 Hz -3.7 %);
   ``[controller.proposed_road.reference] high_cutoff_hz = 0`` and ``cutoff_hz = 1.0`` select
   that trade instead. The cut-off moves continuously (blended between the schedule's 25
   tables; :mod:`pneusus_hil.control.reference`): picking the nearest table stepped x_d''
   whenever the demand crossed to the next one, and the x5 command filter's derivative of
   that step saturated the valve. Built-in suite, 500 Hz, full state: the same comfort (mean
   -36.46 % both; the 5 cm x 5 m bump at 10 m/s -74.3 -> -74.8 %) with 7 % less valve work
   (total variation, ISO roads -7 %, bumps -27 %); on long road waves and ramps (0.2-0.8 Hz
   sines of 4-13 cm, 10-15 cm ramps) a third of it (10,096 -> 3,380 V).
6. **A pre-filtered reference**: a first-order 4 Hz low-pass of the wheel height ahead of the
   road-following filter (``prefilter_cutoff_hz``, a third-order reference). The second-order
   filter's x_d'' = w^2 (z_u - x_d) - 2 d w x_d' holds the raw wheel height, so the velocity
   command's rate, and the rate the x5 command filter takes of it, carry the wheel hop and the
   sensor noise; with the pre-filter x_d'' is a filter state. 4 Hz is the logarithmic middle
   between the top of the cut-off schedule (1.2 Hz) and the wheel hop (12 Hz), chosen before
   the measurement, not fitted to it (2 Hz: valve work -17 % but C -14.8 %; 8 Hz: the best
   comfort, mean -37.3 %, but valve work only -6 %). Built-in suite, 500 Hz, full state, against the
   second-order reference: mean Wk change vs passive -35.8 % -> -36.5 % (A -35.1 -> -37.4,
   B -29.5 -> -30.1, C -18.7 -> -18.3, D -9.6 -> -9.2, bumps -47.3 -> -48.1), the worst case
   +3.3 % -> +4.2 % (the 2 cm x 2 m bump at 20 m/s), max|RSD| >= 1 where passive's is below
   on 4 -> 3 roads, no divergence; the valve's total variation -13 % (C -13 %, D -33 %, but
   A, B and the bumps +9..+14 %: the reference no longer asks the body to follow part of the
   wheel hop, so the valve isolates more of it). Through the daemon's sensor path -8 %; with
   0.1-0.3 mm height noise (4 noise seeds) on class C -13 %, on B -2 %, on the 5 cm x 5 m
   bump +4..+14 %. Most of the valve's noise work comes through the estimated states, not the
   reference: on that bump it is still 12-22 times that without noise (13-28 before).
   ``prefilter_cutoff_hz = 0`` restores the second-order reference.
7. **No venting below the pressure sensor's range** (``pressure_floor_pa``, default -204 kPa,
   the bottom of SensorBellowPressure's DBC range in the paper plant's coordinates; the
   other controllers keep the symmetric +-350 kPa band of
   :func:`~pneusus_hil.control.base.keep_pressure_in_band`). Below it the daemon reads a
   saturated pressure and its range guard closes the valve, so the full-state design vented
   where the car cannot: on the paper plant's sharp bumps to -289..-310 kPa, and the sensor
   path then rode 16-17 % worse than "full state" on three bumps (5 cm x 2 m at 5 m/s, 8 cm
   x 5 m at 10 m/s, 8 cm x 10 m at 20 m/s). With the floor (built-in suite, 500 Hz): every
   sensor-path run within 10 % of its full-state run; full state mean -36.4 -> -36.6 %,
   5 cm x 2 m at 10 m/s +2.6 -> -3.4 % and 8 cm x 2 m at 10 m/s +0.4 -> -2.7 % against
   passive, the 5 cm x 5 m bump at 10 m/s -77.1 -> -77.0 %, ISO B and C unchanged;
   the physical suite and the 27 roads of ``scenarios/suite-robustness.toml`` unchanged
   (a physical corner never vents 2 bar below its static pressure there).

8. **The velocity error's rate from the design model** (``velocity_error_rate = "model"``,
   :class:`~pneusus_hil.control.proposed.ProposedVariant` ``model_velocity_error_rate``). The
   x5 command filter differentiated alpha2 whole, and so -k2 e2 with the measured body
   velocity in it; through the daemon that is an estimate whose error is largest at 5-10 Hz,
   where it reached the command with a gain of about N k2 2 pi f (a 1 mm/s step: 11 V of
   unsaturated command, 0.8 V now). Found off every suite (a Monte Carlo sweep of bumps and
   potholes): on a physical corner's flat road with its 0.1 mm height noise the sensor path
   rode +60.9 % against passive (full state -51 %), a 404 kg car on a 1 cm bump +33 % (the
   estimator's model still at 550 kg). Now the filter takes alpha2 + k2 e2 and the term's
   rate is -k2 (x5 + f2 - x2c'): +1.1 % and +6.6 %. Built-in suite, 500 Hz, full state: mean
   -36.6 -> -36.5 %, ISO B -30.1..-29.5 -> -32.0..-31.4 %, C -18.8..-17.1 -> -20.0..-18.4 %,
   the sharp bumps at 20 m/s +4.2 / +2.5 -> +2.8 / +1.5 %, but the 5 cm x 5 m bump at 10 m/s
   -77.0 -> -74.3 % (the design model has no k_a, which the paper plant adds: with k_a in it
   -77.0 %); the paper plant's slow road following loses the same way (robustness suite: a
   0.5 Hz 4 cm sine -43 -> -31 %, the 10 cm ramp -57 -> -49 %, the +-300 kg load swing
   -83 -> -75 %). On the physical corner (no hidden k_a): built-in suite -29.3 -> -30.1 %,
   robustness suite through the sensor path -7.3 -> -8.1 % with 20-35 % less valve work, and
   80 random bumps and potholes through the sensor path mean -25.5 -> -29.7 %, worst +28.8 ->
   +10.8 %, better than passive on 64 -> 69 (LQR 64). ``filter`` restores the paper's rate
   (bit for bit the law before, with ``saturation_compensation = "off"``, item 17). A
   complementary rate (the model plus the filtered velocity's derivative below 0.3-4 Hz) was
   measured and left out: at 2 Hz it kept the 5 cm x 5 m bump at -75.3 % but the flat noisy
   road at +19.7 %, the light car at +11.3 %.
9. **A reference that moves beyond the widest funnel** (``[controller.funnel] beyond_widest
   = "move_reference"``, shared by every funnel controller with a moving reference;
   :mod:`pneusus_hil.control.funnel`). On the physical corner's 12 cm x 3 m bump at 8 m/s
   (and on class E at 10 m/s) the body rose 10 cm above the road-following reference, past
   0.97 of the widest re-planned funnel: the daemon's funnel supervision went SAFE with an
   intact controller (22 and 11 periods at 500 Hz; the re-engagement restarted the reference
   on the wheel in mid-bump, and the bump's down-slope lost the funnel a second time). Now the
   reference shifts so that e1 stays at that limit (for at most 0.5 s in a row, so a lost
   controller still touches its funnel): no SAFE episode, Wk -1.3 % and -0.0 %;
   the built-in suite (528 runs, 500 Hz) is bit for bit the same, as is every other run of the
   physical robustness suite through the daemon.
10. **An optional rebound guard** (``rebound_guard_m``, default 0 = off): no filling while
   the suspension is extended beyond it and still extending (x1 - x3 > guard, x2 > x4), so the
   law does not hold the body up into the rebound stop when the wheel drops away. Measured
   with 2 cm (half the 4 cm free travel), full state, 500 Hz, Wk against passive, off -> on:
   the physical corner's 7 cm table-top hump at 8 m/s +29.9 -> +17.6 % (the law held the body
   on the plateau and filled as the wheel left it: -10.4 m/s^2 at the stop), its potholes and
   trench +1.9..+4.2 -> +0.4..+1.6 %, the physical robustness suite's mean -9.5 -> -9.6 %
   (0.5 Hz sine -16.7 -> -12.2 %, class E -14.3 -> -17.9 %); the built-in physical suite
   -30.1 -> -30.0 % (class D -12.1 -> -15.6 %, 8 cm bumps -35.4 -> -32.1 %); the paper plant,
   which has no stops, -36.5 -> -36.1 % (8 cm bumps -39.1 -> -36.7 %); the 80 random physical
   bumps through the sensor path mean -29.7 -> -29.1 %, worst +10.8 % both (1 cm: -27.3 %,
   worst +7.7 %). A trade, not a gain everywhere, so it is off; a corner with hard rebound
   stops may want it. The same rule on the compression side as well (no venting while
   compressed beyond 3.2 cm and compressing) made the table-top hump worse (+36.2 %).

11. **A funnel that re-plans at 0.8 of its bound** (``replan_fraction``; the shared default
   0.97 is every other funnel controller's). At 0.97 a body the valve cannot hold rides at
   the funnel edge, where the PPF transform's gain is 1 / (1 - 0.97^2) = 17 times its gain
   at e1 = 0; on a slow, large road wave (off every suite) the law then asked for bursts of
   +-10 V: a 0.2 Hz sine of 10 cm rode +24 % against passive on the paper plant, with 80 %
   of the Wk-weighted acceleration above 1.5 Hz. At 0.8 the gain at a re-plan is 2.8
   times. Measured, 500 Hz, full state, Wk against passive, 0.97 -> 0.8: the built-in suite
   mean -36.5 -> -37.4 % (bumps 5 cm -46.0 -> -48.1 %, 8 cm -39.1 -> -43.2 %, ISO A-D and
   the 5 cm x 5 m bump at 10 m/s unchanged), the physical built-in suite -30.1 -> -30.7 %;
   seven long waves and ramps (0.2-0.8 Hz sines of 4-13 cm, 10-15 cm ramps) on the paper
   plant -23.2 -> -38.3 % (the 0.2 Hz sine +24.0 -> -26.2 %), on the physical corner
   -22.0 -> -38.0 % (a 0.3 Hz sine of 13 cm +53.3 -> +2.3 %). The price: the physical
   corner's 7 cm table-top hump at 8 m/s +29.8 -> +54.6 % (the rebound stop; with
   ``rebound_guard_m = 0.02`` +34.1 %), the physical robustness suite's mean -9.5 -> -9.3 %,
   and max|RSD| on ISO C at 30 m/s, seed 1, 0.99 -> 1.06 (passive 0.92). 0.9 and 0.6 were
   measured beside it (long waves -33.9 / -39.4 %, suite mean -37.0 / -37.6 %, that ISO road's
   RSD 1.02 / 1.10, the table-top hump +52.7 / +51.1 %); re-planning to below the trigger
   (0.9 -> 0.75, 0.97 -> 0.8: a funnel that widens with a margin) made the long waves worse
   than passive by up to +190 %: the step in the bound is a step in the law.

12. **The collapse recovery** (:class:`~pneusus_hil.control.base.PressureGuard`, as for
   sky-hook and LQR; the collapse floor's look-ahead, ``[controller] collapse_horizon_s``, is
   every active controller's): where the design model's suspension has lost its stiffness
   already, the valve fills at the bound whatever the law asks. On ISO 8608 D and E off every
   suite (``scenarios/sweep-rough-roads.toml``, 60 runs) proposed_road collapsed the paper
   plant 3 times full state and 7 times through the sensor path before the floor, 0 and 1 with
   the look-ahead floor alone, 0 and 0 with the recovery; the built-in suite's mean -37.41 %
   before and after.

13. **The feed-forward guard** (``feed_forward_guard_rho_inf``, default 2, 0 = off;
   :func:`~pneusus_hil.control.proposed.guarded_known_terms`): beyond that many rho_inf from
   its reference and moving away from it, the x5 command's rate x3c' (with z2, the known terms
   of w) may cancel the x5 feedback k3 z3 but not reverse it; the share grows linearly over one
   more rho_inf and up to 5 cm/s of relative speed, so the law stays continuous. Found on the
   physical corner's 7 cm table-top hump at 8 m/s (+54.6 % Wk against passive): the body
   overshoots the plateau 2-8 cm above its reference, the valve vents at the bound, and as the
   x5 command rises back (the body decelerating) its rate outweighs k3 = 3 times the error and
   reverses the valve: it re-fills the bellow it has just vented, holds the body up, and the
   wheel dropping off the plateau meets the rebound stop. **It gives way near a stop**
   (``feed_forward_guard_travel_m``, default 2.5 cm; the share falls to 0 over 1 cm more):
   where the feedback would push the suspension further towards a stop (lift a body below its
   reference while extended, lower one above it while compressed), the law's own terms pass.
   Without it the guard was a trade: on the physical corner's 0.3 Hz sine of 13 cm the wheel
   drops faster than the reference follows, the suspension rides on its rebound stop with the
   body below its reference, and the guard filled the bellow against the stop (+2.3 -> +38.4 %
   against passive). Measured, full state, 500 Hz, Wk against passive, off -> default: that
   hump +54.6 -> -2.1 %; two independent samples of 40 random table-top humps on the physical
   corner (3-10 cm, 0.3-2.5 m ramps, 1-8 m plateaus, 3-14 m/s, 460-720 kg) -15.7 -> -26.1 %
   and -15.4 -> -26.4 % (worse than passive on 8 -> 4 and 9 -> 4 of 40); through the sensor
   path (``scenarios/sweep-humps-physical.toml``) -17.5 -> -27.2 %, better than passive on
   32 -> 36 of 40 (sky-hook -29.6 %, 36); through the daemon in lock-step -14.8 -> -24.9 %,
   no period outside ACTIVE; the built-in suite -37.41 % both, the physical one -30.74 ->
   -30.91 %, the robustness suites -9.3 -> -11.3 % (physical) and -19.6 -> -19.4 % (paper
   plant), the long waves -38.0 % both (physical) and -38.3 -> -38.8 % (paper plant), ISO D/E
   off the suites (60 samples) -10.6 -> -10.5 %. The largest losses: the physical 8 cm kerb
   down at 5 m/s -1.9 -> +0.6 % and its 10 cm potholes +1.5..+1.9 -> +3.5..+3.8 %. The travel
   was chosen on these roads (1.5 / 2 / 3 cm: humps -24.0 / -25.3 / -26.5 %, the hump +8.1 /
   +0.5 / -2.1 %); the principle before them (both plants' stops 4 cm from ride height). Beside
   it: no threshold (the clamp wherever it reverses, or beyond |z3| > 1 m/s^2) took the hump to
   +0.4 / +2.5 % but the built-in suite to -25.5 / -36.1 % and the potholes up to +9 %; the
   clamp only after the valve saturated until z3 changes sign -34.5 %; a hard switch at 2 or 3
   rho_inf lost the 13 cm sine (+43 / +46 %), as did judging "moving away" by the body's own
   velocity (+48.5 %) or its velocity relative to the wheel (+27.9 %).

14. **The ride-height balance** (:mod:`pneusus_hil.control.balance`, shared with sky-hook
    and LQR; ``[controller] deflection_balance_time_constant_s``, default 1 s, 0 = off): with
    the suspension deflection's 1 s mean more than 1 cm off ``desired_height_m``, the
    command that would move it further off (a fill only with the bellow above its static
    pressure) is scaled to 0 over 1 cm more, before the pressure guard. Found on the physical
    corner at light loads, where the valve vents a fraction of what it fills and a saturated
    law pumps the bellow up (420 kg, ISO D at 30 m/s: +10.8 -> -3.4 % against passive; the
    45-corner load grid 420-700 kg x ISO B-D x 10-30 m/s -14.6 -> -15.2 %, worse than passive
    on 3 -> 0); the paper plant's built-in suite moves by at most 0.3 points (README).

15. **An optional travel demand** in the reference's cut-off schedule (``[controller.
    proposed_road.reference] travel_demand_start_m`` / ``travel_demand_full_m``, off by
    default, 1 / 2 cm in ``deploy/config/ecu.toml``; :mod:`pneusus_hil.control.reference`): a
    lasting lag behind a change of road level raises the cut-off as a saturated valve does.
    On the physical corner, whose bump stops the lagging reference rode into, its hills
    +30.0 -> +8.2 % against passive and its long waves -37.5 -> -43.8 %, the built-in physical
    suite -31.02 -> -30.70 %; on the paper plant (no stops) its hills +4.3 -> +13.8 % and the
    built-in suite -37.41 -> -37.03 %. The controller does not know whether its corner has
    stops, so the default stays off.

16. **A reference that starts on the body** (``[controller.proposed_road.reference] start =
    "body"``, ``start_cutoff_hz = 0.5``; :mod:`pneusus_hil.control.reference`, "Start"): after
    a reset or a bumpless start x_d begins at the body's measured height and velocity, and the
    offset from the wheel decays at 0.5 Hz, critically damped (the filter's own low cut-off),
    instead of starting on the wheel at rest with the whole offset as tracking error. Found off
    every suite, on random roads starting away from rest (body +-5 cm, +-0.3 m/s, bellow
    +-0.5 bar; 40 per plant): a 4 mm hump at 32 m/s starting 2.8 cm low and falling rode
    +35.4 % against passive, a 1.8 cm bump +10.0 %, a 0.5 Hz sine +17.7 %, while passive
    settled by itself. Measured, 500 Hz, wheel start -> body start, Wk against passive, full
    state: paper plant mean -18.3 -> -24.5 %, worst +35.4 -> +2.0 %; physical corner -24.2 ->
    -27.4 %, but max|RSD| above 1 where passive stays below on 0 -> 3 of its 40 roads (1.005,
    1.10, 1.16: the body returns more slowly, so more travel is in use when the road event
    comes); a faster return was worse for comfort (1.2 Hz: -16.9 / -24.0 %, 2 Hz physical
    -24.5 %) and the body height alone, without its velocity, -20.3 / -25.0 %. Through the
    sensor path the first sample's velocity is the fresh estimator's 0: -18.4 -> -19.9 % and
    -18.0 -> -17.9 % (one physical road, 4.3 cm high and falling at 0.29 m/s, -0.3 -> +20.3 %);
    the same through the daemon in lock-step, no period outside ACTIVE; with the bench's plant
    running from the first frame, as on a car (``benchmarks/daemon_roads.py --no-preroll``),
    -19.9 -> -22.2 % and -22.2 -> -22.8 %. On the built-in suite
    only the three paper-scenario roads change (the rest start at rest): the paper scenario
    -80.6 -> -80.9 % with 218 -> 149 re-plans, the mass step -83.9 -> -84.4 % with 67 -> 0.
    A forced SAFE of the paper scenario at 22 phases: the restart's own deviation (against
    the informed counterfactual) at most 3.90 -> 1.88 mm (``benchmarks/bumpless.py forced``).
    ``start = "wheel"`` restores the start before.

17. **An auxiliary system for the valve's bound** (``saturation_compensation = "auxiliary"``,
    ``saturation_compensation_decay_rate_1_s = 9``, ``saturation_compensation_excess_limit_v =
    20``; :mod:`pneusus_hil.control.proposed`): xi3' = -9 xi3 + g3 sat(u_applied - N w, 20 V)
    in x5's units, z3 = x5 - x3c - xi3, and omega2 takes xi3 as Farrell's compensating signals
    take the next step's. The law kept the whole x5 error of a command the valve could not give
    in z3 (and the velocity error it caused in e2), so after a short event it went on asking for
    what the event had needed: on the 2 cm and 5 cm x 2 m bumps at 20 m/s (0.1 s) it re-filled
    late and rode +2.8 / +1.5 % against passive, the only suite roads where it was worse.
    Measured, 500 Hz, full state, Wk against passive, off -> on: the built-in suite's mean
    -37.43 -> -38.87 % and roads worse than passive 2 -> 0 (those two -3.3 / -0.1 %), ISO A / B
    / C / D -39.2 / -32.1 / -19.9 / -10.5 -> -39.3 / -33.8 / -23.0 / -12.8 %, the 8 cm bumps
    -43.3 -> -42.9 %, the 5 cm x 5 m bump at 10 m/s -74.8 -> -74.7 %; valve total variation
    +7 %; max|RSD| on ISO C at 30 m/s, seed 1, 1.06 -> 1.11 (passive 0.92). Off the suite:
    physical built-in suite -31.00 -> -32.44 %, robustness suites -19.35 -> -20.80 % (paper
    plant) and -11.32 -> -12.26 % (physical), long waves -38.8 -> -40.3 % and -37.5 -> -38.3 %,
    40-road random suites -29.6 -> -31.8 % and -27.3 -> -28.3 %, moving starts -24.5 -> -26.3 %
    and -27.4 -> -28.6 %, 80 random bumps -42.0 -> -43.9 % (paper plant; worse than passive on
    11 -> 7) and -29.6 -> -31.3 % (physical, 11 -> 8), 40 random physical table-top humps
    -27.7 % both (worst +41.6 -> +37.0 %). The two settings are a trade measured on the
    physical corner: without the 20 V limit (a law asking -200 V on a table-top hump counted
    in full) the physical 7 cm table-top hump at 8 m/s rode +9.1 % against passive (-0.1 %
    with it), a 420 kg physical corner on ISO D at 30 m/s +1.7 % (-2.7 %) and the random humps
    -26.0 %, while the built-in suite reached -39.04 % and the 5 cm x 2 m bump at 20 m/s
    -3.0 % (10 / 30 V: +0.5 / -0.7 % on that bump, -1.9 / +1.1 % on the hump); a decay at k3
    (3 1/s) took those humps to -14.1 %, at 30 1/s the robustness suite kept five roads worse
    than passive. ``saturation_compensation = "off"`` gives the law before, float for float
    (``tests/sim/test_results_unchanged.py``).

Tried and left out (each made the suite worse): a first-order low-pass on the virtual x5
command (2-10 Hz: limit cycles, or class C only -5 %), a rate limit on it matched to the valve
(the sharp bumps 12-20 % worse than passive), a partial feed-forward of the nominal spring and
damper force, a rattle-space guard that blocks venting near the bump stops (bump -75 % ->
-44 % and still RSD > 1 on the sharp bumps), a floor on x5 (trades one bump for another),
N(zeta) scaled to about 1/g3 (zeta(0) = 1.75: worse on every rough road), dropping the x5
command's rate from w while it points away from the error (z3 x3c' > 0; Lyapunov-wise only
faster, and aimed at the physical table-top hump, where the law fills with the body above its
reference): the switch chattered, 6-24 kV of valve travel on the long waves, ISO A-D 10-25
points worse; its smooth form (x3c' / (1 + z3 x3c' / c) while z3 x3c' > 0, c = 1 and
10 m^2/s^5) took the hump from +54.6 to +1.1 / +2.7 % and the long waves from -38.3 to
-48.5 / -42.0 %, but the built-in suite's mean to -31.3 / -35.3 % (ISO A-D 1-7 points, the
2 and 5 cm bumps up to +10 %) and the physical robustness suite's to -6.6 / -8.4 % (-9.3 %).

The ``[controller.proposed_road]`` table (:class:`~pneusus_hil.control.parameters.
ProposedRoadSettings`) sets k1, k2, k3, rho_inf_m, pressure_floor_pa, velocity_error_rate,
rebound_guard_m, replan_fraction, feed_forward_guard_rho_inf, feed_forward_guard_travel_m,
saturation_compensation, saturation_compensation_decay_rate_1_s,
saturation_compensation_excess_limit_v and its own ``reference``; the shared
``[controller.reference]``, ``[controller.performance] rho_inf_m`` and ``[controller.funnel]``
trigger and restart fractions do not apply to it.
"""

from __future__ import annotations

import dataclasses
import math

from pneusus_hil.control.parameters import ControllerParameters
from pneusus_hil.control.proposed import ProposedController, ProposedVariant

ROAD_VARIANT = ProposedVariant(
    name="proposed_road", model_velocity_error_rate=True, collapse_recovery=True,
    feed_forward_guard=True, deflection_balance=True, saturation_compensation=True,
)
#: ``velocity_error_rate = "filter"``: the derivative of the command filter, as before.
ROAD_FILTER_RATE_VARIANT = dataclasses.replace(ROAD_VARIANT, model_velocity_error_rate=False)


def road_ready_parameters(parameters: ControllerParameters) -> ControllerParameters:
    """``parameters`` with the gains, funnel width and re-plan fraction, reference and
    pressure floor of ``proposed_road``."""
    road = parameters.proposed_road
    performance = dataclasses.replace(parameters.performance, rho_inf_m=road.rho_inf_m)
    funnel = dataclasses.replace(parameters.funnel, trigger_fraction=road.replan_fraction,
                                 restart_fraction=road.replan_fraction)
    nominal = dataclasses.replace(
        parameters.nominal, bellow_pressure_floor_pa=road.pressure_floor_pa,
        rebound_guard_m=road.rebound_guard_m if road.rebound_guard_m > 0.0 else math.inf,
    )
    return dataclasses.replace(
        parameters,
        k1=road.k1,
        k2=road.k2,
        k3=road.k3,
        performance=performance,
        funnel=funnel,
        reference=road.reference,
        nominal=nominal,
    )


def make_proposed_road(parameters: ControllerParameters, period_s: float) -> ProposedController:
    """The ``proposed_road`` controller stepping every ``period_s`` seconds."""
    road = parameters.proposed_road
    variant = ROAD_VARIANT if road.velocity_error_rate == "model" else ROAD_FILTER_RATE_VARIANT
    variant = dataclasses.replace(
        variant,
        saturation_compensation=road.saturation_compensation == "auxiliary",
        saturation_compensation_decay_rate_1_s=road.saturation_compensation_decay_rate_1_s,
        saturation_compensation_excess_limit_v=road.saturation_compensation_excess_limit_v,
    )
    return ProposedController(road_ready_parameters(parameters), period_s, variant)
