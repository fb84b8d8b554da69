"""Command line of pneusus-hil."""
