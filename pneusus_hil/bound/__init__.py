"""The comfort bound: the best ride any controller could give with this valve on this road.

A finite-horizon optimal control problem over the whole scenario with full knowledge of the road
and the load (preview, so it bounds every causal controller), on the emulator's own plant and
discretisation, solved by IPOPT; a local optimum, an estimate of the limit, not a proof.

* :mod:`~pneusus_hil.bound.plant`: plants the problem accepts (an ``ops``-generic right-hand side).
* :mod:`~pneusus_hil.bound.problem`: the formulation and the solver.
* :mod:`~pneusus_hil.bound.run`: warm start from the best controller, replay, KPIs, outputs.
* :mod:`~pneusus_hil.bound.sizing`: the bound and the controllers as the valve grows.
"""
