"""Replay of logged trials: verify, counterfactual, inspect, the offline player."""
