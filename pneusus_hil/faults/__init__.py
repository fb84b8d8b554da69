"""Fault campaigns: the back-to-back bench (emulator core + daemon core in simulated time) and
the per-fault reaction and recovery measurements built on it."""
