"""The `navstudy` command, the demo and the benchmark: the only layer that wires the packages together."""
