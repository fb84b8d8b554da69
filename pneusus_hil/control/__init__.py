"""Pure discrete-time controllers of the pneumatic suspension and their building blocks."""
