"""Command line of the plant emulator process (filled in by the HIL work)."""


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``pneusus-emulator``."""
    raise SystemExit("pneusus-emulator: not available yet")
