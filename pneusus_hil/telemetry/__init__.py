"""Live telemetry in Rerun: the daemon and the emulator log into one recording.

Design (measured in ``benchmarks/telemetry_cost.py``): the control loop calls one probe per
period (:mod:`~pneusus_hil.telemetry.probes`) that copies a row into a preallocated numpy block
(:mod:`~pneusus_hil.telemetry.batcher`); every 40 ms (or when a block fills its 4 KiB) the block
goes to a separate logger process started with the ``"spawn"`` context, through a bounded pipe
written without waiting, one atomic write per block, dropped and counted when the pipe is full
(:mod:`~pneusus_hil.telemetry.pipe`, :mod:`~pneusus_hil.telemetry.channel`). The logger runs
``SCHED_IDLE``, alone imports Rerun, and sends one ``send_columns`` per plot
(:mod:`~pneusus_hil.telemetry.logger`). Sinks and the reachability check are in
:mod:`~pneusus_hil.telemetry.sink`, the entity layout in :mod:`~pneusus_hil.telemetry.layout`,
the viewer layout in :mod:`~pneusus_hil.telemetry.blueprint`, the 2D quarter car in
:mod:`~pneusus_hil.telemetry.quarter_car`, reading a recording back in
:mod:`~pneusus_hil.telemetry.readback` and the demo's post-run merge in
:mod:`~pneusus_hil.telemetry.merge`.

Importing this package (or the loop-side modules) never imports Rerun.
"""
