"""Quads that fail: faults injected into a simulated swarm (a motor lost, a quad frozen in place,
unresponsive or drifting), their detection from the tracking error or a lost link, and the
keep-out every failed quad becomes for the others."""
