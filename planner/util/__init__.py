"""Machinery with no knowledge of planning: size estimates and limits, interruptible long calls, atomic
file output."""
