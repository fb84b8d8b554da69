"""The controller daemon: its pure parts (safety gate, state machine, configuration).

The impure loop that drains frames, runs the estimator and the controller and transmits the
gated command is assembled from these parts; nothing in this package reads a clock or a bus.
"""
